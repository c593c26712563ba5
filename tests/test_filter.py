"""The safety filter end to end with a real exported model (docs/export.md)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch

from data.datamodule import GridPairDataModule
from export.graph import export_at_level
from ocr_vn.runtime import (
    MODES,
    OBJECTIVES,
    DisturbanceEstimator,
    MotionLead,
    Objective,
    SafetyFilter,
    SpeedLimit,
    StallDetector,
    TieBreak,
    ValueFunction,
    solve_filter_qp,
)
from ocr_vn.runtime.filter import DEFAULT_WEIGHTS, scan_origin
from ocr_vn.runtime.obstacle_motion import ConfiguredSpeed
from ocr_vn.siren import OCRValueNetwork, network_kwargs
from ocr_vn.spec import ControlBox, DeploymentSpec
from ocr_vn.utils import to_origin_frame


@dataclass(frozen=True)
class Case:
    """One query: x_r (3,), the scan (100,) and the disturbance bound (2,) from real validation pairs."""

    state: np.ndarray
    scan: np.ndarray
    bound: np.ndarray
    true_value: float


@pytest.fixture(scope="module")
def fitted(pair_grids: Path, tmp_path_factory) -> tuple[ValueFunction, Case, Case]:
    """A small network fitted for a few seconds on the smoke store and exported, with the safest and
    the least safe of a set of validation pairs, and delta halfway between their predicted values."""
    dm = GridPairDataModule(
        pair_grids, environments_per_batch=2, states_per_origin=50, train_batches_per_epoch=300
    )
    dm.setup("fit")
    torch.manual_seed(0)
    net = OCRValueNetwork(width=64, depth=2, omega_0=10.0, **network_kwargs(dm.deployment_spec))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    for batch in dm.train_dataloader():
        optimizer.zero_grad()
        value, grad = net.value_and_grad(batch["state"], batch["disturbance_bound"], batch["lidar"])
        ((value - batch["value"]).pow(2).mean() + (grad - batch["grad"]).pow(2).sum(-1).mean()).backward()
        optimizer.step()
    pairs = next(iter(dm.val_dataloader()))
    cases = [
        Case(
            pairs["state"][i].numpy(),
            pairs["lidar"][i].numpy(),
            pairs["disturbance_bound"][i].numpy(),
            float(pairs["value"][i]),
        )
        for i in (int(pairs["value"].argmax()), int(pairs["value"].argmin()))
    ]
    with torch.no_grad():
        predicted = [
            net(*(torch.tensor(x[None]) for x in (case.state, case.bound, case.scan))).item()
            for case in cases
        ]
    assert cases[0].true_value > cases[1].true_value + 1.0
    assert predicted[0] > predicted[1] + 0.3, (
        f"the fitted network must rank the pairs as the grid does: {predicted}"
    )
    path = tmp_path_factory.mktemp("filter") / "model.onnx"
    vf = ValueFunction.load(export_at_level(net, dm.deployment_spec, sum(predicted) / 2, path, "test"))
    return vf, cases[0], cases[1]


def test_passes_the_nominal_far_from_obstacles_and_intervenes_near_them(fitted) -> None:
    value_function, far, near = fitted
    safety = SafetyFilter(value_function, mode="ocr_no_de")
    nominal = np.array([1.5, 0.3])
    twist, record = safety(nominal, far.state, far.scan)
    assert not record.active and record.value > record.delta
    np.testing.assert_array_equal(twist, nominal)
    twist, record = safety(nominal, near.state, near.scan)
    assert record.active and record.value <= record.delta
    assert not np.allclose(twist, nominal)
    assert np.all(twist >= value_function.spec.control.lo) and np.all(twist <= value_function.spec.control.hi)
    _, grad = value_function(near.state, record.bound, near.scan)
    # the QP's constraint holds at the returned twist, up to the slack
    theta = near.state[2]
    a = np.array([grad[0] * np.cos(theta) + grad[1] * np.sin(theta), grad[2]])
    c = record.bound[0] * np.hypot(grad[0], grad[1]) + record.bound[1] * abs(grad[2])
    assert a @ twist + record.slack >= c - 1e-6
    assert a @ twist > a @ nominal  # it turned the twist towards safety
    assert safety.faults.interventions == 1 and safety.faults.steps == 2


def test_ablation_modes(fitted) -> None:
    value_function, far, _ = fitted
    no_calibration = SafetyFilter(value_function, mode="ocr_no_cal")
    assert no_calibration.delta == 0.0
    no_estimator = SafetyFilter(value_function, mode="ocr_no_de")
    _, record = no_estimator(np.array([1.0, 0.0]), far.state, far.scan)
    np.testing.assert_array_equal(record.bound, [0.0, 0.0])
    # without an estimator, the full filter assumes the largest disturbance it was trained on
    _, record = SafetyFilter(value_function)(np.array([1.0, 0.0]), far.state, far.scan)
    np.testing.assert_array_equal(record.bound, value_function.spec.disturbance_hi)
    with pytest.raises(ValueError, match=r"available modes: \('ocr', 'ocr_no_de', 'ocr_no_cal'\)"):
        SafetyFilter(value_function, mode="cbf")
    assert MODES == ("ocr", "ocr_no_de", "ocr_no_cal")


def test_the_estimator_feeds_the_bound(fitted) -> None:
    value_function, far, _ = fitted
    estimator = DisturbanceEstimator(
        0.02, value_function.spec.disturbance_lo, value_function.spec.disturbance_hi
    )
    safety = SafetyFilter(value_function, estimator=estimator)
    pose, twist = np.zeros(3), None
    for _ in range(estimator.k + estimator.phi + 1):
        twist, record = safety(np.array([1.0, 0.0]), far.state, far.scan, pose=pose, applied_twist=twist)
        pose = pose + 0.02 * np.array([twist[0] * np.cos(pose[2]), twist[0] * np.sin(pose[2]), twist[1]])
    np.testing.assert_allclose(record.bound, [0.0, 0.0], atol=1e-9)  # an undisturbed robot


def test_sensor_faults_make_it_cautious_and_never_crash(fitted) -> None:
    value_function, far, _ = fitted
    safety = SafetyFilter(value_function, mode="ocr_no_de", max_scan_age=0.3)
    faulty = far.scan.copy()
    faulty[40:60] = np.nan
    faulty[60] = -1.0
    faulty[61] = np.inf
    cleaned, count = safety.clean_scan(faulty)
    assert count == 22 and np.all(cleaned[40:62] == 0.2)
    _, record = safety(np.array([2.0, 0.0]), far.state, faulty)
    assert record.faulty_rays == 22
    # a scan it cannot trust reads as obstacles at the minimum range all round: the filter steps in
    _, record = safety(np.array([2.0, 0.0]), far.state, far.scan[:90])
    assert record.active and safety.faults.wrong_length_scans == 1
    _, record = safety(np.array([2.0, 0.0]), far.state, far.scan, scan_age=1.0)
    assert record.active and safety.faults.stale_scans == 1
    assert safety.faults.bad_readings == 2 * 22  # clean_scan above, then the step
    with pytest.raises(ValueError, match="expected nominal"):
        safety(np.zeros(3), far.state, far.scan)


def test_front_cone_ignores_what_is_behind(fitted) -> None:
    value_function, far, near = fitted
    safety = SafetyFilter(value_function, front_cone=np.pi / 2)
    cleaned, _ = safety.clean_scan(near.scan)
    bearings = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    front = np.abs(bearings) <= np.pi / 4
    np.testing.assert_array_equal(cleaned[front], np.clip(near.scan[front], 0.2, 10.0))
    np.testing.assert_array_equal(cleaned[~front], 10.0)


def test_single_queries_take_the_bound_buffers_and_agree_with_the_batch_path(fitted) -> None:
    value_function, far, near = fitted
    rng = np.random.default_rng(0)
    previous = None
    for case in (far, near):
        for _ in range(20):
            state = case.state.astype(np.float64) + rng.normal(0, 0.1, 3)
            bound = rng.uniform(value_function.spec.disturbance_lo, value_function.spec.disturbance_hi)
            scan = case.scan.astype(np.float64)
            value, grad = value_function(state, bound, scan)
            batch_value, batch_grad = value_function(state[None], bound[None], scan[None])
            # one row both ways (the I/O-bound buffers, a batch of one): float32 round-off at most
            assert grad.shape == (3,)
            np.testing.assert_allclose(value, batch_value[0], rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(grad, batch_grad[0], rtol=1e-5, atol=1e-5)
            if previous is not None:  # an earlier result is not overwritten by the buffers
                np.testing.assert_array_equal(previous[1], previous[2])
            previous = (grad, grad, grad.copy())
    state, bound, scan = far.state.astype(np.float64), np.zeros(2), far.scan.astype(np.float64)
    with pytest.raises(ValueError, match="state holds NaN"):
        value_function(np.array([np.nan, 0.0, 0.0]), bound, scan)
    with pytest.raises(ValueError, match="outside the trained range"):
        value_function(state, np.array([5.0, 0.0]), scan)
    bad_scan = scan.copy()
    bad_scan[3] = 50.0
    with pytest.raises(ValueError, match="lidar reading 50.0 m lies outside"):
        value_function(state, bound, bad_scan)
    bad_scan[3] = np.inf
    with pytest.raises(ValueError, match="lidar holds NaN"):
        value_function(state, bound, bad_scan)


def test_a_clean_scan_takes_the_fast_path_with_the_same_result(fitted) -> None:
    value_function, far, _ = fitted
    for cone in (None, np.pi / 2):
        safety = SafetyFilter(value_function, mode="ocr_no_de", front_cone=cone)
        scan = np.clip(far.scan.astype(np.float64), 0.2, 10.0)
        cleaned, count = safety.clean_scan(scan)
        expected, expected_count = safety.clean_scan(list(scan))  # a list takes the general path
        np.testing.assert_array_equal(cleaned, expected)
        assert count == expected_count == 0 and cleaned is not scan


@dataclass
class StubValueFunction:
    """A value function whose V and dV/dx_r the test sets: the filter's decisions by hand."""

    value: float
    grad: np.ndarray
    spec: DeploymentSpec = field(default_factory=DeploymentSpec)
    delta: float = 0.0

    def __call__(self, state, disturbance_bound, lidar) -> tuple[np.float32, np.ndarray]:
        return np.float32(self.value), np.asarray(self.grad, dtype=np.float32)


HEAD_ON = np.array([-1.0, 0.0, 0.0])  # facing +x, the value falls straight ahead
OPEN_SCAN = np.full(100, 10.0)
BOX = (np.array([0.0, -2.0]), np.array([2.0, 2.0]))


def constraint_holds(grad, theta, bound, twist, slack) -> bool:
    a = np.array([grad[0] * np.cos(theta) + grad[1] * np.sin(theta), grad[2]])
    c = bound[0] * np.hypot(grad[0], grad[1]) + bound[1] * abs(grad[2])
    return a @ twist + slack >= c - 1e-9


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_every_objective_solves_the_same_constraint_exactly(objective: str) -> None:
    grad = np.array([-0.8, 0.3, 0.4], dtype=np.float32).astype(np.float64)
    safety = SafetyFilter(StubValueFunction(-0.1, grad), mode="ocr_no_de", objective=objective)
    nominal, state = np.array([1.5, -0.3]), np.array([0.0, 0.0, 0.2])
    twist, record = safety(nominal, state, OPEN_SCAN)
    assert record.active and record.turn == 0 and not record.blocked  # not head-on: no tie-break
    weights = None if objective == "paper" else DEFAULT_WEIGHTS
    expected, slack = solve_filter_qp(nominal, grad, 0.2, np.zeros(2), *BOX, weights=weights)
    np.testing.assert_array_equal(twist, expected)
    assert record.slack == float(slack) and constraint_holds(grad, 0.2, np.zeros(2), twist, record.slack)


def test_the_weighted_objective_turns_where_the_paper_brakes() -> None:
    grad = np.array([-1.0, 0.0, 0.5])
    twists = {
        objective: SafetyFilter(StubValueFunction(-0.1, grad), mode="ocr_no_de", objective=objective)(
            np.array([1.5, 0.0]), np.zeros(3), OPEN_SCAN
        )[0]
        for objective in ("paper", "weighted")
    }
    assert twists["weighted"][0] > twists["paper"][0] + 0.5  # keeps more speed
    assert twists["weighted"][1] > twists["paper"][1] + 0.5  # by turning left, where V rises


def turning_filter(grad, value=-0.1, **tie_break) -> tuple[SafetyFilter, StubValueFunction]:
    stub = StubValueFunction(value, np.asarray(grad, dtype=np.float64))
    objective = Objective(DEFAULT_WEIGHTS, TieBreak(**tie_break))
    return SafetyFilter(stub, mode="ocr_no_de", objective=objective), stub


def scan_blocked_on(side: int) -> np.ndarray:
    """An open scan with obstacles at 0.5 m in the front quarter on the left (+1) or right (-1)."""
    bearings = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    scan = OPEN_SCAN.copy()
    scan[(side * bearings > 0.2) & (side * bearings < np.pi / 2)] = 0.5
    return scan


def test_tie_break_turns_towards_larger_dv_dtheta_then_the_free_side() -> None:
    nominal = np.array([1.5, 0.0])
    for g3, side in ((0.25, 1), (-0.25, -1)):  # float32-exact, as the network returns them
        safety, _ = turning_filter([-1.0, 0.0, g3])
        twist, record = safety(nominal, np.zeros(3), OPEN_SCAN)
        assert record.turn == side and np.sign(twist[1]) == side
        target = np.array([1.5, side * safety.tie_break.turn_rate])
        expected, slack = solve_filter_qp(
            target, np.array([-1.0, 0.0, g3]), 0.0, np.zeros(2), *BOX, weights=DEFAULT_WEIGHTS
        )
        np.testing.assert_array_equal(twist, expected)
        assert constraint_holds([-1.0, 0.0, g3], 0.0, np.zeros(2), twist, record.slack)
    # dV/dtheta about zero: the freer side of the scan decides; a symmetric scan turns left
    safety, _ = turning_filter(HEAD_ON)
    assert safety(nominal, np.zeros(3), scan_blocked_on(1))[1].turn == -1
    safety, _ = turning_filter(HEAD_ON)
    assert safety(nominal, np.zeros(3), scan_blocked_on(-1))[1].turn == 1
    safety, _ = turning_filter(HEAD_ON)
    assert safety(nominal, np.zeros(3), OPEN_SCAN)[1].turn == 1
    # side="scan" asks the scan first
    safety, _ = turning_filter([-1.0, 0.0, 0.25], side="scan")
    assert safety(nominal, np.zeros(3), scan_blocked_on(1))[1].turn == -1
    safety, _ = turning_filter([-1.0, 0.0, 0.25], side="gradient")
    assert safety(nominal, np.zeros(3), scan_blocked_on(1))[1].turn == 1


def test_the_free_side_is_taken_relative_to_the_current_heading() -> None:
    safety, _ = turning_filter(HEAD_ON)
    # obstacles at scan bearings 0.2 to pi/2: the front-left quarter while the robot still faces
    # the scan's heading, its front-right one once it has turned 90 degrees left
    assert safety.free_side(scan_blocked_on(1), 0.0) == -1
    assert safety.free_side(scan_blocked_on(1), np.pi / 2) == 1


def test_tie_break_holds_its_side_while_active_and_only_head_on() -> None:
    safety, stub = turning_filter([-1.0, 0.0, 0.25])
    nominal = np.array([1.5, 0.0])
    assert safety(nominal, np.zeros(3), OPEN_SCAN)[1].turn == 1
    stub.grad = np.array([-1.0, 0.0, -0.25])  # the gradient now prefers the right: it keeps left
    assert safety(nominal, np.zeros(3), OPEN_SCAN)[1].turn == 1
    stub.value = 1.0  # the filter lets the nominal through: the held side is forgotten
    twist, record = safety(nominal, np.zeros(3), OPEN_SCAN)
    assert not record.active and record.turn == 0
    np.testing.assert_array_equal(twist, nominal)
    stub.value = -0.1
    assert safety(nominal, np.zeros(3), OPEN_SCAN)[1].turn == -1
    # 60 degrees off head-on is outside the default 30 degree cone: the weighted QP alone
    oblique = np.array([-math.cos(math.pi / 3), math.sin(math.pi / 3), 0.0], dtype=np.float32).astype(float)
    safety, _ = turning_filter(oblique)
    twist, record = safety(nominal, np.zeros(3), OPEN_SCAN)
    assert record.turn == 0
    np.testing.assert_array_equal(
        twist, solve_filter_qp(nominal, oblique, 0.0, np.zeros(2), *BOX, weights=DEFAULT_WEIGHTS)[0]
    )


def test_where_the_constraint_cannot_be_met_it_keeps_turning_one_way_in_place() -> None:
    """Facing an obstacle (dV/dv < 0) under the trained maximum bound, no twist of the box meets
    the constraint and the QP turns in place at +-w_max with the sign of dV/dtheta. Near a maximum
    of V over the heading that sign alternates; the filter holds the direction it took first
    (``hold_turn=False``: the QP's corner flips at every step), and forgets it once the constraint
    can be met, the QP drives, or the nominal passes."""
    facing, nominal = np.array([-1.0, 0.0, 0.25]), np.array([1.0, 0.0])
    alternating = [facing * (1, 1, sign) for sign in (1, -1, 1, -1)]  # float32-exact values
    turns = {}
    for hold in (True, False):
        stub = StubValueFunction(-0.1, facing)
        safety = SafetyFilter(stub, mode="ocr", hold_turn=hold)  # no estimator: the trained maximum
        turns[hold] = []
        for grad in alternating:
            stub.grad = grad
            twist, record = safety(nominal, np.zeros(3), OPEN_SCAN)
            assert record.active and twist[0] == 0.0 and abs(twist[1]) == 2.0
            assert constraint_holds(grad, 0.0, record.bound, twist, record.slack)
            turns[hold].append(int(np.sign(twist[1])))
    assert turns == {True: [1, 1, 1, 1], False: [1, -1, 1, -1]}
    # the nominal passes: the held direction is forgotten, the next corner follows dV/dtheta again
    stub = StubValueFunction(-0.1, alternating[0])
    safety = SafetyFilter(stub, mode="ocr")
    assert safety(nominal, np.zeros(3), OPEN_SCAN)[0][1] == 2.0
    stub.value = 1.0
    assert not safety(nominal, np.zeros(3), OPEN_SCAN)[1].active
    stub.value, stub.grad = -0.1, alternating[1]
    assert safety(nominal, np.zeros(3), OPEN_SCAN)[0][1] == -2.0
    # a QP that drives (dV/dv > 0, the constraint still unmet) is not held: it turns as dV/dtheta says
    stub.grad = np.array([0.25, 1.0, 0.25])
    safety = SafetyFilter(stub, mode="ocr")
    for sign in (1, -1):
        stub.grad = np.array([0.25, 1.0, 0.25 * sign])
        twist, record = safety(nominal, np.zeros(3), OPEN_SCAN)
        assert record.slack > 0 and twist[0] == 2.0 and np.sign(twist[1]) == sign


def test_the_stall_detector_says_blocked_after_its_steps() -> None:
    stub = StubValueFunction(-0.1, HEAD_ON)
    safety = SafetyFilter(stub, mode="ocr_no_de", stall=StallDetector(seconds=0.06))
    drive = np.array([1.5, 0.0])
    blocked = [safety(drive, np.zeros(3), OPEN_SCAN)[1].blocked for _ in range(4)]
    assert blocked == [False, False, True, True]  # the paper objective brakes to v = 0 and waits
    # a nominal that does not ask to drive is not blocked, and the count starts again
    assert not safety(np.array([0.3, 0.0]), np.zeros(3), OPEN_SCAN)[1].blocked
    assert not safety(drive, np.zeros(3), OPEN_SCAN)[1].blocked
    stub.value = 1.0  # passing the nominal resets it too
    assert not safety(drive, np.zeros(3), OPEN_SCAN)[1].blocked
    stub.value = -0.1
    assert [safety(drive, np.zeros(3), OPEN_SCAN)[1].blocked for _ in range(3)] == [False, False, True]
    # a filter that keeps the robot moving is not blocked: the value falls only when turning
    stub.grad = np.array([0.0, 0.0, -1.0])
    assert not any(safety(np.array([1.5, 1.0]), np.zeros(3), OPEN_SCAN)[1].blocked for _ in range(5))


def test_bad_objective_options_raise() -> None:
    stub = StubValueFunction(0.0, HEAD_ON)
    with pytest.raises(ValueError, match=r"available objectives: \('paper', 'weighted', 'turn'\)"):
        SafetyFilter(stub, objective="cbf")
    with pytest.raises(ValueError, match=r"got \[1.0, -1.0\]"):
        SafetyFilter(stub, objective=Objective(weights=(1.0, -1.0)))
    with pytest.raises(ValueError, match=r"available: \('gradient', 'scan'\)"):
        TieBreak(side="random")
    with pytest.raises(ValueError, match="turn_rate"):
        TieBreak(turn_rate=0.0)
    with pytest.raises(ValueError, match="stall seconds must be a positive time in s, got 0.0"):
        StallDetector(seconds=0.0)
    with pytest.raises(ValueError, match="stall speeds"):
        StallDetector(speed=1.0, nominal_speed=0.5)
    with pytest.raises(ValueError, match="slack_weight must be positive, got 0.0"):
        SafetyFilter(stub, slack_weight=0.0)  # refused at construction, not at the first step


def test_the_qp_keeps_to_the_robots_box_which_must_lie_inside_the_models() -> None:
    stub = StubValueFunction(0.0, HEAD_ON)
    slow = ControlBox(v=(0.0, 1.0), w=(-1.0, 1.0))
    twist, record = SafetyFilter(stub, box=slow)(np.array([2.0, 2.0]), np.zeros(3), np.full(100, 5.0))
    assert record.active and twist[0] <= 1.0 + 1e-12 and abs(twist[1]) <= 1.0 + 1e-12
    with pytest.raises(ValueError, match=r"the robot's box v \(0.0, 3.0\).*must lie inside"):
        SafetyFilter(stub, box=ControlBox(v=(0.0, 3.0)))


def test_an_objective_is_one_value_named_by_what_it_holds() -> None:
    """``Objective.named`` gives each name's defaults; a value's name follows its weights and tie-break."""
    assert Objective.named("paper") == Objective() and Objective().name == "paper"
    assert Objective.named("weighted") == Objective(DEFAULT_WEIGHTS)
    assert Objective.named("turn") == Objective(DEFAULT_WEIGHTS, TieBreak())
    assert [Objective.named(n).name for n in ("paper", "weighted", "turn")] == ["paper", "weighted", "turn"]
    assert Objective(tie_break=TieBreak()).name == "turn"  # the tie-break on the unweighted QP
    stub = StubValueFunction(-0.1, HEAD_ON)
    safety = SafetyFilter(stub, mode="ocr_no_de", objective="weighted")
    assert safety.objective == Objective(DEFAULT_WEIGHTS) and safety.tie_break is None


def test_with_a_lead_it_decides_at_the_pose_the_robot_will_reach(fitted) -> None:
    """Fed the poses of a constant-twist arc, a filter with a lead of n periods decides as one
    without a lead decides at the pose n periods further along the arc (before n periods: at x_r)."""
    value_function, _, near = fitted
    v, w, dt, n = 0.8, 0.6, 0.02, 10

    def along(t: float) -> np.ndarray:  # the arc from the near case's state, t s later
        x, y, theta = near.state
        return np.array([
            x + v / w * (math.sin(theta + w * t) - math.sin(theta)),
            y - v / w * (math.cos(theta + w * t) - math.cos(theta)),
            theta + w * t,
        ])  # fmt: skip

    led = SafetyFilter(value_function, mode="ocr_no_de", lead=MotionLead(n))
    plain = SafetyFilter(value_function, mode="ocr_no_de")
    nominal, values = np.array([1.0, 0.2]), set()
    for k in range(n + 5):
        pose = along(k * dt)
        twist, record = led(nominal, pose, near.scan, pose=pose)
        ahead = along((k + n if k >= n else k) * dt)
        expected_twist, expected = plain(nominal, ahead, near.scan, pose=pose)
        assert record.value == pytest.approx(expected.value, abs=1e-5)
        assert record.active == expected.active
        np.testing.assert_allclose(twist, expected_twist, atol=1e-4)
        values.add(round(record.value, 6))
    assert len(values) > 2, "the poses must move the value"


RISES_AHEAD = np.array([1.0, 0.0, 0.0])  # facing +x, the value rises straight ahead: the QP drives on


def test_without_a_speed_limit_the_qp_drives_faster_than_the_nominal_asks() -> None:
    """The case a speed limit is for: a nominal that turns in place, and a QP that drives at 1 m/s."""
    safety = SafetyFilter(StubValueFunction(-0.1, RISES_AHEAD))
    twist, record = safety(np.array([0.0, 1.57]), np.zeros(3), OPEN_SCAN)
    # the trained maximum bound makes c = 1 m/s; the slack's price leaves v a hair under it
    assert record.active and twist[0] == pytest.approx(1.0, abs=1e-2)


@pytest.mark.parametrize(
    ("nominal", "limit", "expected"),
    [
        ((0.0, 1.57), SpeedLimit(), 0.2),  # turning in place: the floor
        ((0.5, 0.0), SpeedLimit(), 0.5),  # the nominal's own speed
        ((0.5, 0.0), SpeedLimit(share=1.5, floor=0.0), 0.75),  # a share of it
        ((0.0, 1.57), SpeedLimit(share=1.0, floor=5.0), 1.0),  # a floor above the box's is the QP's own
    ],
)
def test_a_speed_limit_caps_the_interventions_forward_speed(nominal, limit, expected) -> None:
    safety = SafetyFilter(StubValueFunction(-0.1, RISES_AHEAD), speed_limit=limit)
    twist, record = safety(np.array(nominal), np.zeros(3), OPEN_SCAN)
    assert record.active and twist[0] == pytest.approx(expected, abs=1e-2)
    # the constraint a . omega >= c (a = (1, 0), c = 1 m/s) is met with the slack the cap costs
    assert record.slack == pytest.approx(max(0.0, 1.0 - expected), abs=1e-2)


def test_a_speed_limit_only_ever_removes_faster_twists() -> None:
    """Over random queries: v never exceeds the cap; where the QP without one already kept under it,
    the limited QP returns the same twist; the constraint holds with the slack reported."""
    rng = np.random.default_rng(7)
    limit, capped = SpeedLimit(share=0.8, floor=0.3), 0
    for _ in range(300):
        grad, theta = rng.normal(size=3), float(rng.uniform(-np.pi, np.pi))
        nominal = np.array([rng.uniform(0.0, 2.0), rng.uniform(-2.0, 2.0)])
        state = np.array([0.0, 0.0, theta])
        free, _ = SafetyFilter(StubValueFunction(-0.1, grad), hold_turn=False)(nominal, state, OPEN_SCAN)
        safety = SafetyFilter(StubValueFunction(-0.1, grad), hold_turn=False, speed_limit=limit)
        twist, record = safety(nominal, state, OPEN_SCAN)
        cap = max(limit.share * nominal[0], limit.floor)
        assert twist[0] <= cap + 1e-12 and abs(twist[1]) <= 2.0 + 1e-12
        assert constraint_holds(record.grad, theta, record.bound, twist, record.slack)
        if free[0] <= cap:
            np.testing.assert_allclose(twist, free, atol=1e-9)
        else:
            capped += 1
    assert capped > 10  # the cap did bind in a fair share of the cases


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"share": -0.5}, "share must be >= 0, got -0.5"),
        ({"floor": float("nan")}, "floor must be a finite number, got nan"),
        ({"share": True}, "share must be a finite number, got True"),
    ],
)
def test_a_bad_speed_limit_is_refused_by_name(values, message) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        SpeedLimit(**values)


def test_an_obstacle_speed_raises_dbar_xy_up_to_the_trained_maximum(fitted) -> None:
    value_function, far, _ = fitted
    hi = value_function.spec.disturbance_hi
    still = SafetyFilter(value_function, mode="ocr_no_de")
    walking = SafetyFilter(value_function, mode="ocr_no_de", obstacle_speed=ConfiguredSpeed(0.4))
    running = SafetyFilter(value_function, mode="ocr_no_de", obstacle_speed=ConfiguredSpeed(hi[0] + 0.5))
    nominal, pose = np.array([1.0, 0.0]), np.zeros(3)
    _, record = still(nominal, far.state, far.scan, pose=pose)
    assert record.bound.tolist() == [0.0, 0.0] and record.obstacle_speed == 0.0
    _, record = walking(nominal, far.state, far.scan, pose=pose)
    assert record.bound == pytest.approx([0.4, 0.0]) and not record.bound_clipped
    assert record.obstacle_speed == pytest.approx(0.4)
    _, record = running(nominal, far.state, far.scan, pose=pose)
    assert record.bound == pytest.approx([hi[0], 0.0]) and record.bound_clipped
    # without a pose the scans cannot be placed: the obstacles' speed is not read
    _, record = walking(nominal, far.state, far.scan)
    assert record.obstacle_speed == 0.0


def test_the_scan_origin_inverts_the_relative_state() -> None:
    scan_pose, pose = np.array([1.0, -2.0, 2.5]), np.array([1.7, -1.1, -2.9])
    np.testing.assert_allclose(scan_origin(pose, to_origin_frame(pose, scan_pose))[:2], scan_pose[:2])
    assert np.cos(scan_origin(pose, to_origin_frame(pose, scan_pose))[2] - scan_pose[2]) == pytest.approx(1.0)
