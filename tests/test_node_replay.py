"""Event logs through the node: a live run recorded, replayed with LCM's file provider, measured."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import lcm
import numpy as np
import pytest

from data.geometry import render_scan
from ocr_node.link import RobotLink, scan_message
from ocr_node.loop import Channels, NodeLoop
from ocr_node.node import Limits, SafetyNode
from ocr_node.ocr_lcm import pose_t, status_t, twist_t
from ocr_node.replay import EventRecorder, Outputs, read_scans, replay_figures, replay_log
from ocr_vn.runtime import ValueFunction
from ocr_vn.spec import LidarSpec

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 20_000  # us
LIDAR = LidarSpec()
PEDESTRIAN = np.array([[2.4, 0.0, 0.3]])  # in view from 1.0 to 2.0 s
DROPOUT = (3.0, 3.6)  # s without scans


@pytest.fixture(scope="module")
def value_function(smoke_model: Path) -> ValueFunction:
    return ValueFunction.load(smoke_model)


def robot_scan(t: float, pose: np.ndarray) -> np.ndarray:
    """The scan of an open floor, with the pedestrian in it between 1 and 2 s."""
    obstacles = PEDESTRIAN if 1.0 <= t < 2.0 else np.zeros((0, 3))
    return render_scan(pose, obstacles, LIDAR)


def record_drive(value_function: ValueFunction, path: Path, seconds: float = 4.0) -> None:
    """A robot driving along x at 0.5 m/s (its nominal; open loop, as a recorded drive) with a
    10 Hz LiDAR, through a node on memq://, every message recorded as lcm-logger would."""
    lc = lcm.LCM("memq://")
    clock = {"now": 0}
    recorder = EventRecorder(lc, path, lambda: clock["now"])
    NodeLoop(SafetyNode.from_model(value_function), lc, clock=None)
    link = RobotLink(lc, LIDAR)
    for i in range(round(seconds / 0.02)):
        clock["now"] = now = i * PERIOD
        t, pose = now / 1e6, np.array([0.5 * now / 1e6, 0.0, 0.0])
        if i % 5 == 0 and not DROPOUT[0] <= t < DROPOUT[1]:
            link.send_scan(now, robot_scan(t, pose))
        link.send_nominal(now, np.array([0.5, 0.0]))
        link.send_pose(now, pose)
        link.wait(now)
    recorder.close()


@pytest.fixture(scope="module")
def drive_log(value_function: ValueFunction, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "drive.lcmlog"
    record_drive(value_function, path)
    return path


def events(path: Path, channel: str) -> list[bytes]:
    return [e.data for e in lcm.EventLog(str(path)) if e.channel == channel]


def test_a_replay_with_lcms_file_provider_publishes_what_the_live_run_did(
    value_function: ValueFunction, drive_log: Path, tmp_path: Path
) -> None:
    channels = Channels()
    recorded = {name: events(drive_log, getattr(channels, name)) for name in vars(channels)}
    assert {name: len(v) for name, v in recorded.items()} == {
        "scan": 34, "pose": 200, "nominal": 200, "safe": 200, "status": 200,
    }  # fmt: skip
    outputs = replay_log(drive_log, SafetyNode.from_model(value_function), out=tmp_path / "replayed.lcmlog")
    assert [t.encode() for t in outputs.twists] == recorded["safe"]
    assert [s.encode() for s in outputs.statuses] == recorded["status"]
    assert events(tmp_path / "replayed.lcmlog", channels.safe) == recorded["safe"]
    stamps = [e.timestamp for e in lcm.EventLog(str(tmp_path / "replayed.lcmlog"))]
    assert stamps == sorted(stamps) and stamps[-1] == 199 * PERIOD


def test_a_scan_dropout_in_a_log_is_a_fail_safe_stop_within_one_period_of_the_limit(
    value_function: ValueFunction, drive_log: Path
) -> None:
    outputs = replay_log(drive_log, SafetyNode.from_model(value_function))
    figures = replay_figures(read_scans(drive_log), outputs)
    assert figures.fail_safe_stops == {"SCAN_STALE": 1} and figures.steps == 200
    stale = next(s for s in outputs.statuses if s.faults & status_t.SCAN_STALE)
    last_scan = 2.9  # s, the last scan before the dropout
    assert 0 < stale.utime / 1e6 - last_scan - Limits().scan <= 0.02 + 1e-9
    back = next(s for s in outputs.statuses if s.utime >= DROPOUT[1] * 1e6)
    assert back.faults & status_t.SCAN_STALE == 0 and not back.stopped


def status(utime: int, v_nominal: float, active: bool = False, faults: int = 0) -> status_t:
    message = status_t()
    message.utime, message.nominal, message.active, message.faults = utime, [v_nominal, 0.0], active, faults
    message.stopped = bool(faults)
    return message


def twist(utime: int, v: float) -> twist_t:
    message = twist_t()
    message.utime, message.v = utime, v
    return message


def test_the_figures_of_a_replay() -> None:
    """Scans every 0.1 s; an obstacle in view from 1.0 to 1.9 s; the node intervenes at 1.04 s,
    stops at 1.10 s, passes the nominal again at 2.10 s; a stop by the filter at 0.5 s with
    nothing in view (false); a fail-safe stop at 3.0 s."""
    scans = []
    for i in range(40):
        ranges = np.full(100, 10.0)
        if 10 <= i < 20:
            ranges[50] = 1.5  # straight ahead
        scans.append(scan_message(i * 100_000, ranges, LIDAR))
    scans[25].ranges = list(scans[25].ranges)
    scans[25].ranges[0] = 1.0  # behind the robot: not in view
    outputs = Outputs(Channels())
    for i in range(200):
        now = i * PERIOD
        t = now / 1e6
        v, active, faults = 1.0, False, 0
        if 0.5 <= t < 0.6:
            v, active = 0.0, True
        elif 1.04 <= t < 2.1:
            v, active = (0.3 if t < 1.1 else 0.0), True
        elif 3.0 <= t < 3.2:
            v, faults = 0.0, status_t.SCAN_STALE
        outputs.twists.append(twist(now, v))
        outputs.statuses.append(status(now, 1.0, active, faults))
    figures = replay_figures(scans, outputs)
    assert figures.time_to_stop == pytest.approx([0.10])
    assert figures.time_to_intervene == pytest.approx([0.04])
    assert figures.time_to_resume == pytest.approx([0.10])
    assert figures.false_stops == 1 and figures.fail_safe_stops == {"SCAN_STALE": 1}
    for i in range(55, 105):  # it only slows while the obstacle is in view: no stop
        outputs.twists[i] = twist(i * PERIOD, 0.3)
    figures = replay_figures(scans, outputs)
    assert len(figures.time_to_stop) == 1 and math.isnan(figures.time_to_stop[0])


def test_the_replay_command_prints_the_figures(smoke_model: Path, drive_log: Path, tmp_path: Path) -> None:
    command = [sys.executable, "-m", "ocr_node.replay", "--model", smoke_model]
    result = subprocess.run(
        [*command, drive_log, "--out", tmp_path / "out.lcmlog"], cwd=ROOT, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert f"200 steps replayed from {drive_log}" in result.stdout
    assert "fail-safe stops   : {'SCAN_STALE': 1}" in result.stdout
    assert len(events(tmp_path / "out.lcmlog", "SAFE_COMMAND")) == 200
    missing = subprocess.run([*command, tmp_path / "none.lcmlog"], cwd=ROOT, capture_output=True, text=True)
    assert missing.returncode != 0 and "no event log at" in missing.stderr


def rewritten(source: Path, path: Path, change) -> Path:
    """``source``'s events with ``change(channel, index on the channel, data)`` -> data (None drops)."""
    counts: dict[str, int] = {}
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for event in lcm.EventLog(str(source)):
        index = counts[event.channel] = counts.get(event.channel, -1) + 1
        data = change(event.channel, index, event.data)
        if data is not None:
            log.write_event(event.timestamp, event.channel, data)
    log.close()
    return path


def test_an_undecodable_scan_in_a_log_is_refused_and_the_figures_still_printed(
    smoke_model: Path, drive_log: Path, tmp_path: Path
) -> None:
    """As the live node: the scan is refused (a fail-safe stop until the next scan), counted, and
    left out of the figures' scans."""
    scan = ("LIDAR_SCAN", 10)
    cut = rewritten(
        drive_log, tmp_path / "cut.lcmlog", lambda c, i, data: data[:50] if (c, i) == scan else data
    )
    assert len(read_scans(cut)) == 33
    command = [sys.executable, "-m", "ocr_node.replay", "--model", smoke_model, cut]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "200 steps replayed" in result.stdout and "scans refused     : 1" in result.stdout
    assert "'SCAN_REJECTED': 1" in result.stdout
    assert "scan message could not be decoded as ocr_lcm.scan_t" in result.stderr


@pytest.mark.parametrize(
    ("stamp", "message"),
    [
        (
            lambda utime: utime * 1000,
            "ahead of the node's time (1200000 us): expected at most 0.050 s ahead (nanoseconds?)",
        ),
        (lambda utime: utime + 1_000_000, "1.000 s ahead of the node's time"),
        (lambda utime: utime + 10**13, "s ahead of the node's time"),
        (lambda utime: 0, "not newer than the latest"),
    ],
    ids=["nanoseconds", "1 s ahead", "far future", "zero"],
)
def test_a_pose_with_a_bad_stamp_in_a_log_is_refused_alone(
    value_function: ValueFunction, drive_log: Path, tmp_path: Path, stamp, message: str, caplog
) -> None:
    """The replay is the replay of the log without that pose: the good stream goes on."""

    def bad(channel: str, index: int, data: bytes) -> bytes:
        if (channel, index) != ("ROBOT_STATE", 60):
            return data
        pose = pose_t.decode(data)
        pose.utime = stamp(pose.utime)
        return pose.encode()

    log = rewritten(drive_log, tmp_path / "bad.lcmlog", bad)
    without = rewritten(
        drive_log, tmp_path / "without.lcmlog", lambda c, i, d: None if (c, i) == ("ROBOT_STATE", 60) else d
    )
    outputs = replay_log(log, SafetyNode.from_model(value_function))
    expected = replay_log(without, SafetyNode.from_model(value_function))
    assert len(outputs.twists) == len(expected.twists) == 200
    assert [t.encode() for t in outputs.twists] == [t.encode() for t in expected.twists]
    assert outputs.refused_stamps == (0 if message.startswith("not newer") else 1)
    assert any(message in r.getMessage() for r in caplog.records), [r.getMessage() for r in caplog.records]


def test_a_file_that_is_not_an_event_log_is_named(smoke_model: Path, tmp_path: Path) -> None:
    command = [sys.executable, "-m", "ocr_node.replay", "--model", smoke_model]
    text = tmp_path / "notes.lcmlog"
    text.write_text("not an event log\n")
    result = subprocess.run([*command, text], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert f"{text} is not an LCM event log (lcm-logger's format)" in result.stderr
    assert "sync word 0xEDA1DA01, the file with 0x6E6F7420" in result.stderr
    usage = subprocess.run([*command, "--help"], cwd=ROOT, capture_output=True, text=True)
    assert usage.stdout.startswith("usage: python -m ocr_node.replay ")
