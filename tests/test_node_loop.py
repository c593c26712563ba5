"""The node on LCM (in-process memq:// only): bindings, imports, schedule, watchdog, channels, CLI."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import lcm
import numpy as np
import pytest

from ocr_node.__main__ import add_node_arguments, node_of
from ocr_node.link import RobotLink, scan_message
from ocr_node.loop import Channels, NodeLoop, stamp_problem
from ocr_node.node import Limits, SafetyNode
from ocr_node.ocr_lcm import status_t, twist_t
from ocr_vn.runtime import SpeedLimit, ValueFunction
from ocr_vn.runtime.profiles import PROFILES
from ocr_vn.spec import ControlBox

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 20_000  # us
SCAN = np.full(100, 10.0)


@pytest.fixture(scope="module")
def value_function(smoke_model: Path) -> ValueFunction:
    return ValueFunction.load(smoke_model)


class Bus:
    """A node on memq:// in message time, a robot link beside it, and every output it published."""

    def __init__(self, value_function: ValueFunction, channels: Channels | None = None, **node_options):
        self.lc = lcm.LCM("memq://")
        self.node = SafetyNode.from_model(value_function, **node_options)
        self.loop = NodeLoop(self.node, self.lc, channels=channels, clock=None)
        self.link = RobotLink(self.lc, value_function.spec.lidar, channels)
        self.twists: list[twist_t] = []
        self.statuses: list[status_t] = []
        channels = channels or Channels()
        self.lc.subscribe(channels.safe, lambda _, data: self.twists.append(twist_t.decode(data)))
        self.lc.subscribe(channels.status, lambda _, data: self.statuses.append(status_t.decode(data)))

    def drain(self) -> None:
        while self.lc.handle_timeout(0) > 0:
            pass

    def drive(self, steps: int, start: int = 0, pose_every: int = 1, scan: bool = True, nominal: bool = True):
        """Inputs at 50 Hz from step ``start`` (a pose every ``pose_every`` steps, a scan every fifth)."""
        for i in range(start, start + steps):
            now = i * PERIOD
            if scan and i % 5 == 0:
                self.link.send_scan(now, SCAN)
            if nominal:
                self.link.send_nominal(now, np.array([1.0, 0.0]))
            if i % pose_every == 0:
                self.link.send_pose(now, np.array([0.02 * i, 0.0, 0.0]))
            self.drain()


def test_the_committed_bindings_are_what_lcm_gen_writes(tmp_path: Path) -> None:
    types = sorted((ROOT / "ocr_node" / "lcmtypes").glob("*.lcm"))
    assert [t.name for t in types] == ["pose_t.lcm", "scan_t.lcm", "status_t.lcm", "twist_t.lcm"]
    subprocess.run([Path(lcm.LCM_BIN_DIR) / "lcm-gen", "-p", "--ppath", tmp_path, *types], check=True)
    written = {p.name: p.read_text() for p in (tmp_path / "ocr_lcm").glob("*.py")}
    committed = {p.name: p.read_text() for p in (ROOT / "ocr_node" / "ocr_lcm").glob("*.py")}
    assert written == committed, "rerun: lcm-gen -p --ppath ocr_node ocr_node/lcmtypes/*.lcm"


def test_the_node_imports_neither_torch_nor_jax_nor_mujoco() -> None:
    code = (
        "import sys; import ocr_node.__main__, ocr_node.replay, ocr_node.link; "
        "print(sorted({'torch', 'jax', 'mujoco', 'sim', 'data', 'hydra', 'lightning'} & set(sys.modules)))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "[]"


def test_a_step_on_every_pose_and_a_faster_estimator_decimated(value_function: ValueFunction) -> None:
    bus = Bus(value_function)
    bus.drive(50)
    assert [t.utime for t in bus.twists] == [i * PERIOD for i in range(50)]
    assert [s.utime for s in bus.statuses] == [t.utime for t in bus.twists]
    assert not any(s.stopped for s in bus.statuses)
    fast = Bus(value_function)
    for i in range(200):  # poses at 200 Hz
        now = i * PERIOD // 4
        if i % 20 == 0:
            fast.link.send_scan(now, SCAN)
        fast.link.send_nominal(now, np.array([1.0, 0.0]))
        fast.link.send_pose(now, np.array([0.005 * i, 0.0, 0.0]))
        fast.drain()
    gaps = np.diff([t.utime for t in fast.twists])
    assert len(fast.twists) in (50, 51) and np.all(gaps[1:] == PERIOD)


@pytest.mark.parametrize(
    ("held", "flag", "limit"),
    [
        ("pose", status_t.POSE_STALE, Limits().pose),
        ("scan", status_t.SCAN_STALE, Limits().scan),
        ("nominal", status_t.NOMINAL_STALE, Limits().nominal),
    ],
)
def test_every_fail_safe_engages_within_one_control_period_of_its_limit(
    value_function: ValueFunction, held: str, flag: int, limit: float
) -> None:
    """The input stops at step 49; the others go on (a held pose leaves the watchdog to step)."""
    bus = Bus(value_function)
    bus.drive(50)
    last = 49 * PERIOD if held != "scan" else 45 * PERIOD
    options = {"pose_every": 10**9} if held == "pose" else {held: False}
    bus.drive(40, start=50, **options)
    flagged = [s for s in bus.statuses if s.faults & flag]
    assert flagged, f"no {held} fail-safe"
    late = (flagged[0].utime - last) / 1e6 - limit
    assert 0 < late <= PERIOD / 1e6 + 1e-9
    steps = [s.utime for s in bus.statuses]
    assert np.all(np.diff(steps) <= 1.5 * PERIOD)  # published at the control rate throughout
    assert all(s.stopped == (held != "nominal") for s in flagged)


def test_without_any_input_the_node_publishes_stops_at_the_control_rate(
    value_function: ValueFunction,
) -> None:
    """Live (a wall clock): the watchdog alone steps, every step a stop with its reasons."""
    lc = lcm.LCM("memq://")
    loop = NodeLoop(SafetyNode.from_model(value_function), lc)
    statuses: list[status_t] = []
    lc.subscribe(Channels().status, lambda _, data: statuses.append(status_t.decode(data)))
    loop.spin(0.15)
    while lc.handle_timeout(0) > 0:
        pass
    assert len(statuses) == loop.steps >= 2
    assert all(
        s.stopped and s.faults == status_t.NO_SCAN | status_t.NO_POSE | status_t.NO_NOMINAL for s in statuses
    )
    assert statuses[0].reason == "no pose yet; no scan yet; no nominal twist yet: zero nominal"
    assert np.all(np.diff([s.utime for s in statuses]) >= PERIOD)


def test_malformed_messages_are_faults_not_crashes(value_function: ValueFunction) -> None:
    bus = Bus(value_function)
    bus.drive(10)
    channels = Channels()
    for channel in (
        channels.nominal,
        channels.scan,
        channels.pose,
    ):
        bus.lc.publish(channel, b"not an lcm message")
    bus.drain()
    bus.drive(2, start=10, scan=False, nominal=False)  # valid poses again; no nominal, no scan
    broken = bus.statuses[-1]
    assert broken.faults == status_t.NOMINAL_INVALID | status_t.SCAN_REJECTED and broken.stopped
    assert "scan message could not be decoded as ocr_lcm.scan_t" in broken.reason


def test_channel_names_are_options(value_function: ValueFunction) -> None:
    channels = Channels("SCAN_2", "STATE_2", "CMD_IN", "CMD_OUT", "STATUS_2")
    bus = Bus(value_function, channels)
    other = RobotLink(bus.lc, value_function.spec.lidar)  # on the default names: ignored
    other.send_pose(0, np.zeros(3))
    bus.drain()
    assert bus.twists == []
    bus.drive(3)
    assert len(bus.twists) == 3 and not bus.statuses[-1].stopped


def test_a_scan_of_another_layout_is_logged_once_with_its_values(
    value_function: ValueFunction, caplog: pytest.LogCaptureFixture
) -> None:
    bus = Bus(value_function)
    bus.drive(5)
    lidar = value_function.spec.lidar
    for i in range(5, 10):
        wrong = scan_message(i * PERIOD, np.full(360, 5.0), lidar)
        bus.lc.publish(Channels().scan, wrong.encode())
        bus.drive(1, start=i, scan=False)
    refused = [r for r in caplog.records if r.levelname == "ERROR"]
    assert len(refused) == 1 and "scan: scan layout differs" in refused[0].getMessage()
    assert "num_ranges 360 != 100" in refused[0].getMessage()
    assert bus.statuses[-1].stopped and bus.statuses[-1].faults == status_t.SCAN_REJECTED


def test_the_command_line_node(smoke_model: Path, tmp_path: Path) -> None:
    run = [sys.executable, "-m", "ocr_node"]
    missing = subprocess.run(
        [*run, "--model", tmp_path / "none.onnx"], cwd=ROOT, capture_output=True, text=True
    )
    assert missing.returncode != 0 and f"no exported model at {tmp_path / 'none.onnx'}" in missing.stderr
    box = subprocess.run(
        [*run, "--model", smoke_model, "--box", "0", "3", "-2", "2"], cwd=ROOT, capture_output=True, text=True
    )
    assert box.returncode != 0 and "must lie inside the model's box" in box.stderr
    ran = subprocess.run(
        [*run, "--model", smoke_model, "--lcm-url", "memq://", "--duration", "0.2", "--rate", "25"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    assert "100 rays from -pi, ranges [0.2, 10] m" in ran.stderr and "25 Hz" in ran.stderr
    assert "no pose yet" in ran.stderr and "steps, 0 scans refused" in ran.stderr


def test_the_speed_limit_is_an_option_checked_before_the_node_runs(smoke_model: Path) -> None:
    parser = argparse.ArgumentParser()
    add_node_arguments(parser)

    def speed_limit(*options: str) -> SpeedLimit | None:
        return node_of(parser.parse_args(["--model", str(smoke_model), *options]))[0].filter.speed_limit

    assert speed_limit() is None  # eq. 16's whole box
    assert speed_limit("--speed-limit", "0.5", "0.1") == SpeedLimit(share=0.5, floor=0.1)
    with pytest.raises(SystemExit, match="ocr_node: speed limit share must be >= 0, got -1.0"):
        speed_limit("--speed-limit", "-1", "0")


def test_the_obstacle_motion_option_gives_the_filter_its_source_of_obstacle_speed(smoke_model: Path) -> None:
    from ocr_vn.runtime.obstacle_motion import ConfiguredSpeed, ScanMotionEstimator

    parser = argparse.ArgumentParser()
    add_node_arguments(parser)

    def motion(*options: str):
        return node_of(parser.parse_args(["--model", str(smoke_model), *options]))[0].filter.obstacle_speed

    assert motion() is None
    bound = motion("--obstacle-motion", "bound", "--obstacle-speed", "1.2")
    assert isinstance(bound, ConfiguredSpeed) and bound.speed == 1.2
    scan = motion("--obstacle-motion", "scan", "--obstacle-window", "0.3")
    assert isinstance(scan, ScanMotionEstimator) and scan.window_time == 0.3
    with pytest.raises(SystemExit, match="ocr_node: .*-1"):
        motion("--obstacle-motion", "bound", "--obstacle-speed", "-1")


def test_a_profile_gives_the_node_the_box_and_lead_the_benchmark_ran_with(smoke_model: Path) -> None:
    """``--profile NAME`` is the simulator's policy NAME as the filter sees it; flags override it."""
    from sim.robots import POLICIES
    from sim.robots.go1.trot import SLOW_TROT, TROT, tracked_box

    parser = argparse.ArgumentParser()
    add_node_arguments(parser)

    def node(*options: str) -> SafetyNode:
        return node_of(parser.parse_args(["--model", str(smoke_model), *options]))[0]

    for name, profile in PROFILES.items():
        policy = POLICIES[name]
        assert (profile.box, profile.lead) == (policy.box, policy.lead), name
        built = node("--profile", name)
        assert built.box == (policy.box or built.filter.value_function.spec.control)
        assert (built.filter.lead.steps if built.filter.lead else 0) == round(policy.lead / 0.02), name
    assert POLICIES["go1_true_state"].box == PROFILES["go1"].box  # the same trot on the true state
    # a Go1 profile's box is the box its trot tracks
    assert (PROFILES["go1"].box, PROFILES["go1_slow"].box) == (tracked_box(TROT), tracked_box(SLOW_TROT))
    overridden = node("--profile", "go1", "--lead", "0", "--box", "0", "0.5", "-1", "1")
    assert overridden.filter.lead is None and overridden.box == ControlBox(v=(0.0, 0.5), w=(-1.0, 1.0))
    assert node().filter.lead is None  # no profile: no lead, the model's box


EPOCH = 1_750_000_000_000_000  # us, a robot's wall clock in 2025


@pytest.mark.parametrize("live", [True, False], ids=["wall clock", "message time"])
def test_a_pose_stamped_1_s_ahead_is_refused_without_displacing_the_stream(
    value_function: ValueFunction, caplog: pytest.LogCaptureFixture, live: bool
) -> None:
    lc = lcm.LCM("memq://")
    clock = {"now": EPOCH}
    node = SafetyNode.from_model(value_function)
    loop = NodeLoop(node, lc, clock=(lambda: clock["now"]) if live else None)
    link = RobotLink(lc, value_function.spec.lidar)
    statuses: list[status_t] = []
    lc.subscribe(Channels().status, lambda _, data: statuses.append(status_t.decode(data)))
    for i in range(100):
        clock["now"] = now = EPOCH + i * PERIOD
        if i % 5 == 0:
            link.send_scan(now, SCAN)
        link.send_nominal(now, np.array([1.0, 0.0]))
        if i == 50:
            link.send_pose(now + 1_000_000, np.array([0.02 * i, 0.0, 0.0]))
        link.send_pose(now, np.array([0.02 * i, 0.0, 0.0]))
        while lc.handle_timeout(0) > 0:
            pass
    assert [s.utime for s in statuses] == [EPOCH + i * PERIOD for i in range(100)]
    assert not any(s.stopped for s in statuses)
    assert loop.refused_stamps == 1
    refused = [r.getMessage() for r in caplog.records if "refused" in r.getMessage()]
    assert len(refused) == 1 and "pose stamped 1.000 s ahead of the node's time" in refused[0]
    assert "expected at most 0.050 s ahead: refused" in refused[0]


def test_after_a_gap_the_watchdog_catches_up_only_until_every_limit_passed(
    value_function: ValueFunction,
) -> None:
    """A minute without any input in a log: the watchdog steps until the longest limit (the
    scan's 0.3 s) has passed, then at the present; the stream is back at its first pose."""
    bus = Bus(value_function)
    bus.drive(50)
    bus.drive(10, start=50 + 3000)
    gap = [s for s in bus.statuses if 49 * PERIOD < s.utime < 3050 * PERIOD]
    assert len(gap) <= bus.loop._catch_up + 1 == 17
    assert (
        gap[-1].stopped
        and gap[-1].faults == status_t.SCAN_STALE | status_t.POSE_STALE | status_t.NOMINAL_STALE
    )
    after = [s for s in bus.statuses if s.utime >= 3050 * PERIOD]
    assert [s.utime for s in after] == [i * PERIOD for i in range(3050, 3060)]
    assert not any(s.stopped for s in after)


@pytest.mark.parametrize(
    ("utime", "message"),
    [
        (0, "pose stamped 1750000000.000 s behind the node's time (1750000000000000 us): expected at most "
         "10 s behind (an unset stamp?): refused"),
        (EPOCH * 1000, "pose stamped 1750000000000000000 us: expected microseconds, at most "
         "4102444800000000 (the year 2100) (nanoseconds?): refused"),
        (EPOCH + 10**9, "pose stamped 1000.000 s ahead of the node's time (1750000000000000 us): expected at "
         "most 0.050 s ahead: refused"),
        (EPOCH - 10**9, "pose stamped 1000.000 s behind the node's time"),
        (EPOCH + 40_000, None),
        (EPOCH - 5_000_000, None),
    ],
)  # fmt: skip
def test_implausible_stamps_say_what_was_expected(utime: int, message: str | None) -> None:
    problem = stamp_problem("pose", utime, EPOCH, 0.05, 10.0)
    assert problem == message or (message is not None and problem.startswith(message))
    assert stamp_problem("pose", 1200 * 1000, 1200, 0.05, 10.0).endswith("(nanoseconds?): refused")


def test_a_provider_that_cannot_publish_is_refused_by_name(smoke_model: Path, tmp_path: Path) -> None:
    log = lcm.EventLog(str(tmp_path / "x.log"), "w", overwrite=True)
    log.write_event(0, "ROBOT_STATE", b"")
    log.close()
    run = [sys.executable, "-m", "ocr_node", "--model", smoke_model, "--duration", "0.2"]
    url = f"file://{tmp_path / 'x.log'}?speed=0"
    result = subprocess.run([*run, "--lcm-url", url], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert f"--lcm-url {url} is LCM's file provider reading a log, which cannot publish" in result.stderr
    assert f"python -m ocr_node.replay {tmp_path / 'x.log'}" in result.stderr
    bogus = subprocess.run([*run, "--lcm-url", "bogus://x"], cwd=ROOT, capture_output=True, text=True)
    assert bogus.returncode != 0 and "no LCM provider for --lcm-url 'bogus://x'" in bogus.stderr
    usage = subprocess.run(
        [sys.executable, "-m", "ocr_node", "--help"], cwd=ROOT, capture_output=True, text=True
    )
    assert usage.stdout.startswith("usage: python -m ocr_node ")
