"""The safety node's core (no LCM): the runtime filter behind fresh inputs, and each fail-safe."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from data.geometry import render_scan
from ocr_node.link import pose_message, scan_message, twist_message
from ocr_node.node import Limits, SafetyNode
from ocr_node.ocr_lcm import status_t
from ocr_vn.runtime import DisturbanceEstimator, SafetyFilter, ValueFunction
from ocr_vn.utils import to_origin_frame

PERIOD = 20_000  # us, 50 Hz
OBSTACLE = np.array([[1.6, 0.2, 0.4]])  # a pillar ahead of the robot's start
NOMINAL = np.array([0.8, 0.1])


@pytest.fixture(scope="module")
def value_function(smoke_model: Path) -> ValueFunction:
    return ValueFunction.load(smoke_model)


def float32(values: np.ndarray) -> np.ndarray:
    """Values as a scan_t carries them (float32), back in float64."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def wire(message):
    """``message`` as a subscriber decodes it."""
    return type(message).decode(message.encode())


def unicycle(pose: np.ndarray, twist: np.ndarray, dt: float = PERIOD * 1e-6) -> np.ndarray:
    return pose + dt * np.array([twist[0] * math.cos(pose[2]), twist[0] * math.sin(pose[2]), twist[1]])


class Drive:
    """Feeds a node the inputs of a robot moving with the node's twists: a pose every step, a
    scan of ``OBSTACLE`` every ``scan_every`` steps, the nominal every step (each can be held)."""

    def __init__(self, node: SafetyNode, lidar, scan_every: int = 5):
        self.node, self.lidar, self.scan_every = node, lidar, scan_every
        self.index, self.pose, self.twist = 0, np.zeros(3), np.zeros(2)

    def step(self, scan: bool = True, pose: bool = True, nominal: bool = True):
        now = self.index * PERIOD
        if pose:
            self.node.receive_pose(wire(pose_message(now, self.pose)))
        if scan and self.index % self.scan_every == 0:
            ranges = render_scan(self.pose, OBSTACLE, self.lidar)
            assert self.node.receive_scan(wire(scan_message(now, ranges, self.lidar))) is None
        if nominal:
            self.node.receive_nominal(wire(twist_message(now, NOMINAL)))
        twist, status = self.node.step(now)
        assert twist.utime == status.utime == now
        self.twist = np.array([twist.v, twist.w])
        self.pose = unicycle(self.pose, self.twist)
        self.index += 1
        return twist, status


def test_behind_fresh_inputs_the_node_is_the_runtime_filter(value_function: ValueFunction) -> None:
    """Step for step the same twists and records as SafetyFilter fed x_r, the scan's age, the pose
    and the applied twist directly (docs/export.md), past the estimator's warm-up."""
    node = SafetyNode.from_model(value_function)
    spec = value_function.spec
    reference = SafetyFilter(
        value_function, estimator=DisturbanceEstimator(0.02, spec.disturbance_lo, spec.disturbance_hi)
    )
    drive, previous, scan_pose, scan = Drive(node, spec.lidar), None, None, None
    for _ in range(260):
        if drive.index % drive.scan_every == 0:
            scan_pose, scan = drive.pose.copy(), float32(render_scan(drive.pose, OBSTACLE, spec.lidar))
        age = (drive.index % drive.scan_every) * 0.02
        expected, record = reference(
            NOMINAL, to_origin_frame(drive.pose, scan_pose), scan, age, drive.pose, previous
        )
        twist, status = drive.step()
        previous = expected
        assert (twist.v, twist.w) == tuple(expected)
        assert status.faults == 0 and not status.stopped and status.reason == ""
        assert (status.value, status.active, status.slack) == (record.value, record.active, record.slack)
        assert list(status.bound) == list(record.bound) and list(status.grad) == list(record.grad)
        assert status.scan_age == pytest.approx(age, abs=1e-12) and status.pose_age == 0.0
    assert list(status.bound) != list(spec.disturbance_hi)  # past its warm-up, the estimator's bound
    assert status.delta == value_function.delta


def test_x_r_is_the_pose_relative_to_the_pose_at_the_scans_stamp(value_function: ValueFunction) -> None:
    """A scan stamped between two poses is placed at their interpolation."""
    node = SafetyNode.from_model(value_function, mode="ocr_no_de")
    lidar = value_function.spec.lidar
    before, after, now = np.array([0.0, 0.0, 0.1]), np.array([0.04, 0.01, 0.14]), np.array([0.2, 0.05, 0.3])
    ranges = float32(render_scan(before, OBSTACLE, lidar))
    node.receive_pose(pose_message(0, before))
    node.receive_pose(pose_message(PERIOD, after))
    node.receive_scan(scan_message(PERIOD // 4, ranges, lidar))
    node.receive_pose(pose_message(2 * PERIOD, now))
    node.receive_nominal(twist_message(2 * PERIOD, NOMINAL))
    _, status = node.step(2 * PERIOD)
    value, _ = value_function(to_origin_frame(now, before + 0.25 * (after - before)), np.zeros(2), ranges)
    assert status.faults == 0 and status.value == float(value)
    wrong, _ = value_function(to_origin_frame(now, before), np.zeros(2), ranges)
    assert status.value != float(wrong)


def test_no_scan_yet_stops_and_says_so(value_function: ValueFunction) -> None:
    node = SafetyNode.from_model(value_function)
    twist, status = Drive(node, value_function.spec.lidar).step(scan=False)
    assert (twist.v, twist.w) == (0.0, 0.0) and status.stopped
    assert status.faults == status_t.NO_SCAN and status.reason == "no scan yet"
    assert math.isnan(status.value) and math.isnan(status.scan_age)
    assert list(status.bound) == list(value_function.spec.disturbance_hi)  # the estimator still ran


@pytest.mark.parametrize("limit", [0.3, 0.15])
def test_a_stale_scan_stops_within_one_control_period_of_its_limit(
    value_function: ValueFunction, limit: float
) -> None:
    node = SafetyNode.from_model(value_function, limits=Limits(scan=limit))
    drive = Drive(node, value_function.spec.lidar)
    drive.step()
    statuses = [drive.step(scan=False)[1] for _ in range(30)]
    moving = [s for s in statuses if not s.stopped]
    first_stop = next(s for s in statuses if s.stopped)
    assert moving and all(s.scan_age <= limit for s in moving)
    assert limit < first_stop.scan_age <= limit + PERIOD * 1e-6 + 1e-9
    assert first_stop.faults == status_t.SCAN_STALE
    assert first_stop.reason == f"scan stale: {first_stop.scan_age:.3f} s > {limit:.3f} s"
    assert all(s.stopped for s in statuses[statuses.index(first_stop) :])
    drive.index = 5 * (drive.index // 5 + 1)  # the next scan comes
    twist, status = drive.step()
    assert not status.stopped and status.faults == 0


def test_a_missing_or_stale_pose_stops_and_restarts_the_estimator(value_function: ValueFunction) -> None:
    node = SafetyNode.from_model(value_function, limits=Limits(pose=0.1))
    lidar, hi = value_function.spec.lidar, list(value_function.spec.disturbance_hi)
    first = Drive(node, lidar).step(pose=False)[1]
    assert first.stopped and first.faults == status_t.NO_POSE and first.reason == "no pose yet"
    drive = Drive(SafetyNode.from_model(value_function, limits=Limits(pose=0.1)), lidar)
    for _ in range(220):  # past the estimator's warm-up: its bound is below the conservative one
        status = drive.step()[1]
    assert list(status.bound) != hi and not status.stopped
    held = [drive.step(pose=False)[1] for _ in range(8)]
    first_stop = next(s for s in held if s.stopped)
    assert 0.1 < first_stop.pose_age <= 0.1 + PERIOD * 1e-6 + 1e-9
    assert first_stop.faults == status_t.POSE_STALE and first_stop.reason.startswith("pose stale: ")
    assert all(s.pose_age <= 0.1 for s in held[: held.index(first_stop)])
    assert (drive.twist == 0).all() and math.isnan(first_stop.value)
    status = drive.step()[1]
    assert not status.stopped and list(status.bound) == hi  # the estimator starts again from its default


def test_a_non_finite_pose_stops_until_a_finite_one_comes(value_function: ValueFunction) -> None:
    node = SafetyNode.from_model(value_function)
    drive = Drive(node, value_function.spec.lidar)
    drive.step()
    assert node.receive_pose(pose_message(PERIOD, np.array([0.1, np.nan, 0.0]))) is not None
    twist, status = node.step(PERIOD)
    assert status.stopped and status.faults == status_t.POSE_INVALID and (twist.v, twist.w) == (0, 0)
    assert status.reason == "pose not finite: (0.1, nan, 0.0)"
    drive.index = 2
    assert not drive.step()[1].stopped


def test_a_future_stamp_counts_as_stale(value_function: ValueFunction) -> None:
    node = SafetyNode.from_model(value_function, limits=Limits(future=0.05))
    drive = Drive(node, value_function.spec.lidar)
    drive.step()
    node.receive_pose(pose_message(PERIOD + 200_000, drive.pose))
    status = node.step(PERIOD)[1]
    assert status.stopped and status.faults == status_t.POSE_STALE
    assert status.reason == "pose stamped 0.200 s in the future (clocks out of step?)"


def test_a_missing_stale_or_non_finite_nominal_reads_as_zero(value_function: ValueFunction) -> None:
    lidar = value_function.spec.lidar
    drive = Drive(SafetyNode.from_model(value_function, limits=Limits(nominal=0.1)), lidar)
    status = drive.step(nominal=False)[1]
    assert status.faults == status_t.NO_NOMINAL and list(status.nominal) == [0.0, 0.0] and not status.stopped
    held = [drive.step(nominal=i == 0)[1] for i in range(8)]
    assert list(held[0].nominal) == list(NOMINAL) and held[0].faults == 0
    stale = next(s for s in held if s.faults)
    assert stale.faults == status_t.NOMINAL_STALE and 0.1 < stale.nominal_age <= 0.12 + 1e-9
    assert list(stale.nominal) == [0.0, 0.0] and not stale.stopped and math.isfinite(stale.value)
    drive.node.receive_nominal(twist_message(drive.index * PERIOD, np.array([math.inf, 0.0])))
    status = drive.step(nominal=False)[1]
    assert status.faults == status_t.NOMINAL_INVALID and list(status.nominal) == [0.0, 0.0]
    assert status.reason == "nominal not finite: (inf, 0.0): zero nominal"


def test_a_nominal_outside_the_box_is_clipped_to_it(value_function: ValueFunction) -> None:
    box = replace(value_function.spec.control, v=(0.0, 1.0))
    node = SafetyNode.from_model(value_function, box=box)
    drive = Drive(node, value_function.spec.lidar)
    node.receive_nominal(twist_message(0, np.array([1.7, -3.0])))
    status = drive.step(nominal=False)[1]
    assert status.faults == status_t.NOMINAL_CLIPPED and list(status.nominal) == [1.0, -2.0]
    assert "outside the box v (0.0, 1.0), w (-2.0, 2.0)" in status.reason


def test_faulty_readings_are_treated_as_the_runtime_treats_them(value_function: ValueFunction) -> None:
    """NaN, infinite and negative readings: the filter reads them as the minimum range, the robot
    keeps going, and the status counts them."""
    lidar = value_function.spec.lidar
    node = SafetyNode.from_model(value_function, mode="ocr_no_de")
    reference = SafetyFilter(value_function, mode="ocr_no_de")
    ranges = float32(render_scan(np.zeros(3), OBSTACLE, lidar))
    ranges[[3, 40, 77]] = [np.nan, np.inf, -1.0]
    node.receive_pose(pose_message(0, np.zeros(3)))
    node.receive_nominal(twist_message(0, NOMINAL))
    assert node.receive_scan(scan_message(0, ranges, lidar)) is None
    twist, status = node.step(0)
    expected, record = reference(NOMINAL, np.zeros(3), ranges, 0.0, np.zeros(3), None)
    assert (twist.v, twist.w) == tuple(expected) and status.value == record.value
    assert status.faulty_rays == 3 and status.faults == status_t.FAULTY_RAYS and not status.stopped
    assert status.reason == "3 faulty readings read as the minimum range"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"rays": 360}, "num_ranges 360 != 100"),
        ({"angle_min": 0.0}, "angle_min 0.000000 rad, angle_increment 0.062832 rad != -3.141593, 0.062832"),
        ({"angle_increment": -2 * math.pi / 100}, "angle_increment -0.062832 rad"),
        ({"range_max": 12.0}, "range_max 12 m != 10 m"),
        ({"range_min": 0.15}, "range_min 0.15 m != 0.2 m"),
        ({"sensor_offset": [0.1, 0.0]}, "sensor_offset x 0.1 m != 0 m"),
    ],
)
def test_a_scan_of_another_layout_is_refused_with_the_values(
    value_function: ValueFunction, change: dict, message: str
) -> None:
    lidar = value_function.spec.lidar
    node = SafetyNode.from_model(value_function)
    drive = Drive(node, lidar)
    drive.step()
    scan = scan_message(PERIOD, np.full(change.pop("rays", lidar.num_rays), 5.0), lidar)
    for name, value in change.items():
        setattr(scan, name, value)
    problem = node.receive_scan(scan)
    assert problem.startswith("scan layout differs from the model's contract: ") and message in problem
    twist, status = node.step(PERIOD)
    assert status.stopped and status.faults == status_t.SCAN_REJECTED and status.reason == problem
    assert (twist.v, twist.w) == (0.0, 0.0) and node.rejected_scans == 1
    drive.index = 5
    assert not drive.step()[1].stopped  # a scan of the contract's layout is taken again


def test_limits_must_be_non_negative_seconds() -> None:
    with pytest.raises(ValueError, match="limit pose must be a finite number of seconds >= 0, got -0.1"):
        Limits(pose=-0.1)


def test_the_lead_is_fed_every_period_and_forgets_the_motion_over_a_pose_gap(
    value_function: ValueFunction,
) -> None:
    """A node with a lead feeds it a pose every period, also while its scan is stale (the filter
    is then not called), and forgets the motion when the pose goes missing."""
    node = SafetyNode.from_model(value_function, limits=Limits(pose=0.1, scan=0.1), lead=0.1)
    lead, drive = node.filter.lead, Drive(node, value_function.spec.lidar)
    assert lead.steps == 5
    for _ in range(10):
        drive.step()
    assert lead._count == 10 and lead._motion != (0.0, 0.0, 0.0)
    for _ in range(10):  # the scan goes stale: the node stops without calling the filter
        status = drive.step(scan=False)[1]
    assert status.stopped and status.faults & status_t.SCAN_STALE and lead._count == 20
    drive.step(pose=False)
    for _ in range(6):
        status = drive.step(pose=False)[1]
    assert status.faults & status_t.POSE_STALE and lead._count == 0 and lead._motion == (0.0, 0.0, 0.0)
