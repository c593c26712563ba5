"""The safety node's core, without LCM: the latest scan, pose and nominal twist in, a safe twist out.

``SafetyNode`` keeps the latest message of each input (``receive_scan``, ``receive_pose``,
``receive_nominal``: the LCM types of ``ocr_node.ocr_lcm``) and ``step(now)`` returns the twist to
apply and its ``status_t``. It is ``ocr_vn.runtime.SafetyFilter`` (paper eq. 15-16) behind the
fail-safes a robot process needs, each with its flag and its reason in the status:

- no scan yet, a scan older than ``Limits.scan``, or a scan whose layout differs from the
  model's contract (refused on arrival, the message naming each differing value): stop;
- no pose yet, a pose older than ``Limits.pose``, a non-finite one or one beyond
  ``MAX_POSITION``: stop, and the disturbance estimator starts again (its history no longer
  describes the motion);
- no nominal twist, one older than ``Limits.nominal`` or a non-finite one: the nominal is zero
  (the filter still runs); one outside the robot's box is clipped to it;
- NaN, infinite or negative readings: as the runtime treats them (read as the minimum range, so
  the filter intervenes rather than trusts them), counted in ``faulty_rays``.

A stamp more than ``Limits.future`` ahead of the node's clock is a clock fault and counts as
stale (``ocr_node.loop`` refuses such a stamp on arrival, so that it never displaces the good
stream). A scan, pose or nominal twist older than the one held is not the latest: it is ignored.
Stops are a zero twist; the filter's record (value, bound, ...) is reported whenever the network
could be queried.

The network is queried at x_r, the latest pose relative to the pose at the scan's time
(docs/export.md), looked up in the pose history (interpolated between the two poses around it). The
estimator expects one new pose per control period; a step without one feeds it the latest pose
again, which reads as a disturbance (more caution, not less) until the pose limit stops the robot.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ocr_node.ocr_lcm import pose_t, scan_t, status_t, twist_t
from ocr_vn.runtime import (
    DisturbanceEstimator,
    FilterRecord,
    Objective,
    SafetyFilter,
    SpeedLimit,
    ValueFunction,
    motion_lead,
)
from ocr_vn.runtime.obstacle_motion import ObstacleSpeed
from ocr_vn.spec import ControlBox, LidarSpec
from ocr_vn.utils import to_origin_frame, wrap_angle

CONTROL_RATE = 50.0  # Hz: the control period of 0.02 s that the estimator's windows and the episodes use
STOPS = (
    status_t.NO_SCAN | status_t.SCAN_STALE | status_t.SCAN_REJECTED
    | status_t.NO_POSE | status_t.POSE_STALE | status_t.POSE_INVALID
)  # fmt: skip
ANGLE_TOLERANCE = 1e-4  # rad: a float32 bearing of the contract's layout is within 1e-6
LENGTH_TOLERANCE = 1e-4  # m, for ranges and the sensor offset
POSE_HISTORY = 1024  # poses kept for the scan's pose (20 s at 50 Hz)
MAX_POSITION = 1e7  # m, about the Earth's diameter: a larger coordinate is no estimate (nor float32)


@dataclass(frozen=True)
class Limits:
    """How old an input may be (s) before its fail-safe engages.

    Attributes:
        scan: a 10 Hz LiDAR's third missed scan (older than this: stop).
        pose: five control periods at 50 Hz (older: stop).
        nominal: older than this, the nominal twist is zero.
        future: a stamp this far ahead of the node's clock counts as stale (unsynchronised clocks).
    """

    scan: float = 0.3
    pose: float = 0.1
    nominal: float = 0.25
    future: float = 0.05

    def __post_init__(self) -> None:
        for name in ("scan", "pose", "nominal", "future"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"limit {name} must be a finite number of seconds >= 0, got {value!r}")


def layout_differences(scan: scan_t, lidar: LidarSpec) -> list[str]:
    """``field value != contract value`` for each way ``scan``'s layout differs from ``lidar``'s."""
    problems = []
    if scan.num_ranges != lidar.num_rays:
        problems.append(f"num_ranges {scan.num_ranges} != {lidar.num_rays}")
    else:
        contract = lidar.bearings()
        with np.errstate(invalid="ignore", over="ignore"):  # NaN or infinite angles: refused below
            bearings = scan.angle_min + scan.angle_increment * np.arange(scan.num_ranges)
            worst = float(np.max(np.abs(wrap_angle(bearings - contract))))
        if not worst <= ANGLE_TOLERANCE:  # NaN fails too
            problems.append(
                f"angle_min {scan.angle_min:.6f} rad, angle_increment {scan.angle_increment:.6f} rad != "
                f"{contract[0]:.6f}, {contract[1] - contract[0]:.6f} (bearings off by up to {worst:.3g} rad)"
            )
    for name, value, expected in (
        ("range_min", scan.range_min, lidar.min_range),
        ("range_max", scan.range_max, lidar.max_range),
        ("sensor_offset x", scan.sensor_offset[0], lidar.mounting_offset[0]),
        ("sensor_offset y", scan.sensor_offset[1], lidar.mounting_offset[1]),
    ):
        if not abs(value - expected) <= LENGTH_TOLERANCE:
            problems.append(f"{name} {value:.4g} m != {expected:.4g} m")
    return problems


class SafetyNode:
    """``SafetyFilter`` with the robot process's fail-safes (see the module docstring).

    Args:
        safety: the runtime filter (its model, mode, estimator, level, objective, box).
        box: the robot's twist box, the one ``safety`` keeps to (nominal twists are clipped to it).
        control_period: s between control steps, the estimator's eta.
        limits: the inputs' age limits.
    """

    def __init__(
        self, safety: SafetyFilter, box: ControlBox, control_period: float, limits: Limits | None = None
    ):
        if not control_period > 0:
            raise ValueError(f"control_period must be positive (s), got {control_period}")
        self.filter = safety
        self.lidar = safety.lidar
        self.box = box
        self.control_period = float(control_period)
        self.limits = limits or Limits()
        self.rejected_scans = 0
        self._scan: tuple[int, np.ndarray] | None = None
        self._rejection: str | None = None  # why the latest scan was refused
        self._poses: deque[tuple[int, np.ndarray]] = deque(maxlen=POSE_HISTORY)
        self._pose_problem: str | None = None  # why the latest pose was refused
        self._nominal: twist_t | None = None
        self._nominal_problem: str | None = None  # why the latest nominal was refused
        self._applied: np.ndarray | None = None  # the twist returned by the last step

    @classmethod
    def from_model(
        cls,
        value_function: ValueFunction,
        control_period: float = 1 / CONTROL_RATE,
        mode: str = "ocr",
        objective: Objective | str = "paper",
        delta: float | None = None,
        box: ControlBox | None = None,
        limits: Limits | None = None,
        lead: float = 0.0,
        speed_limit: SpeedLimit | None = None,
        obstacle_speed: ObstacleSpeed | None = None,
    ) -> SafetyNode:
        """The node of an exported model, its filter built as the episodes build theirs.

        ``box`` is the twists the robot tracks (inside the model's; None: the model's), ``delta``
        overrides the calibrated level, ``mode`` and ``objective`` (an ``Objective`` or its name)
        are ``SafetyFilter``'s, ``lead`` (s) is how far ahead the filter queries the value
        (``ocr_vn.runtime.motion_lead``; the low-level policy's, ``sim.robots.PolicyKind.lead``),
        ``speed_limit`` caps an intervention's forward speed by the nominal's (None: the whole box),
        ``obstacle_speed`` adds moving obstacles' speed to dbar_xy (``ocr_vn.runtime.obstacle_motion``:
        a configured bound, or an estimate from the node's consecutive scans; None: they stand still).
        """
        spec = value_function.spec
        box = spec.control if box is None else box
        estimator = None  # ocr_no_de fixes the bound at zero; ocr_no_cal keeps the estimator
        if mode != "ocr_no_de":
            estimator = DisturbanceEstimator(control_period, spec.disturbance_lo, spec.disturbance_hi)
        safety = SafetyFilter(
            value_function, mode=mode, estimator=estimator, delta=delta, objective=objective, box=box,
            lead=motion_lead(lead, control_period), speed_limit=speed_limit, control_period=control_period,
            obstacle_speed=obstacle_speed,
        )  # fmt: skip
        return cls(safety, box, control_period, limits)

    def receive_scan(self, scan: scan_t | None) -> str | None:
        """Keeps ``scan`` as the latest one, or refuses it: returns why (None when accepted).

        None stands for a message that could not be decoded.
        """
        if scan is None:
            problem = "scan message could not be decoded as ocr_lcm.scan_t"
        else:
            differences = layout_differences(scan, self.lidar)
            problem = differences and "scan layout differs from the model's contract: " + "; ".join(
                differences
            )
        if not problem and self._scan is not None and scan.utime < self._scan[0]:
            # a late or reordered scan is not the latest one: keep the newer
            return f"scan at {scan.utime} us is older than the latest ({self._scan[0]} us): ignored"
        if problem:
            self.rejected_scans += 1
            self._rejection = problem
            return problem
        self._rejection = None
        self._scan = (scan.utime, np.array(scan.ranges, dtype=np.float64))
        return None

    def receive_pose(self, pose: pose_t | None) -> str | None:
        """Keeps ``pose`` (appended to the history), or refuses it: returns why (None when accepted)."""
        if pose is None:
            self._pose_problem = "pose message could not be decoded as ocr_lcm.pose_t"
        elif not all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
            self._pose_problem = f"pose not finite: ({pose.x}, {pose.y}, {pose.theta})"
        elif not (abs(pose.x) <= MAX_POSITION and abs(pose.y) <= MAX_POSITION):
            self._pose_problem = (
                f"pose position ({pose.x:.4g}, {pose.y:.4g}) m: expected |x|, |y| <= {MAX_POSITION:g} m"
            )
        elif self._poses and pose.utime <= self._poses[-1][0]:
            # an older or repeated estimate is not the latest one: keep the history in time order
            return f"pose at {pose.utime} us is not newer than the latest ({self._poses[-1][0]} us): ignored"
        else:
            self._pose_problem = None
            self._poses.append((pose.utime, np.array([pose.x, pose.y, pose.theta])))
        return self._pose_problem

    def receive_nominal(self, nominal: twist_t | None) -> str | None:
        """Keeps ``nominal`` as the latest nominal twist, or refuses it: returns why (None when kept)."""
        if nominal is None:
            self._nominal_problem = "nominal message could not be decoded as ocr_lcm.twist_t: zero nominal"
        elif not (math.isfinite(nominal.v) and math.isfinite(nominal.w)):
            self._nominal_problem = f"nominal not finite: ({nominal.v}, {nominal.w}): zero nominal"
        elif self._nominal is not None and nominal.utime < self._nominal.utime:
            latest = self._nominal.utime
            return f"nominal at {nominal.utime} us is older than the latest ({latest} us): ignored"
        else:
            self._nominal_problem = None
            self._nominal = nominal
        return self._nominal_problem

    def forget(self, after: int) -> None:
        """Drops the inputs held that are stamped after ``after`` (us): those of a timeline that
        turned out false (``ocr_node.loop``); the estimator starts again if a pose went."""
        if self._scan is not None and self._scan[0] > after:
            self._scan = None
        if self._nominal is not None and self._nominal.utime > after:
            self._nominal = None
        if self._poses and self._poses[-1][0] > after:
            while self._poses and self._poses[-1][0] > after:
                self._poses.pop()
            self._applied = None
            self.filter.reset_history()

    def step(self, now: int) -> tuple[twist_t, status_t]:
        """One control step at ``now`` (microseconds on the inputs' clock): the twist and its status."""
        faults = _Faults(now, self.limits.future)
        pose = self._checked_pose(faults)
        scan = self._checked_scan(faults)
        nominal = self._checked_nominal(faults)
        status = faults.status
        twist, record, bound = np.zeros(2), None, None
        if pose is None:
            self.filter.reset_history()  # the estimator's and the lead's poses no longer describe the motion
            self._applied = None
        elif scan is None:
            bound, status.bound_clipped = self.filter.disturbance_bound(pose, self._applied)
            self._applied = twist
        else:
            scan_utime, ranges = scan
            relative = to_origin_frame(pose, self._pose_at(scan_utime))
            twist, record = self.filter(nominal, relative, ranges, status.scan_age, pose, self._applied)
            self._applied = twist
            if record.faulty_rays:
                faults.add(
                    status_t.FAULTY_RAYS, f"{record.faulty_rays} faulty readings read as the minimum range"
                )
        status.stopped = bool(status.faults & STOPS)
        status.reason = "; ".join(faults.reasons)
        status.nominal = nominal.tolist()
        _fill_record(status, record, bound, self.filter.delta)
        out = twist_t()
        out.utime, out.v, out.w = now, float(twist[0]), float(twist[1])
        return out, status

    def _checked_pose(self, faults: _Faults) -> np.ndarray | None:
        """The latest pose (3,) if it is usable, else None with its fault."""
        faults.status.pose_age = math.nan
        if self._pose_problem is not None:
            faults.add(status_t.POSE_INVALID, self._pose_problem)
        elif not self._poses:
            faults.add(status_t.NO_POSE, "no pose yet")
        else:
            stamp, pose = self._poses[-1]
            faults.status.pose_age, fresh = faults.age("pose", stamp, self.limits.pose, status_t.POSE_STALE)
            return pose if fresh else None
        return None

    def _checked_scan(self, faults: _Faults) -> tuple[int, np.ndarray] | None:
        """The latest scan (its utime and ranges) if it is usable, else None with its fault."""
        faults.status.scan_age = math.nan
        if self._rejection is not None:
            faults.add(status_t.SCAN_REJECTED, self._rejection)
        elif self._scan is None:
            faults.add(status_t.NO_SCAN, "no scan yet")
        else:
            faults.status.scan_age, fresh = faults.age(
                "scan", self._scan[0], self.limits.scan, status_t.SCAN_STALE
            )
            return self._scan if fresh else None
        return None

    def _checked_nominal(self, faults: _Faults) -> np.ndarray:
        """The latest nominal twist (2,), clipped to the box; zero with its fault when not usable."""
        faults.status.nominal_age = math.nan
        if self._nominal_problem is not None:
            faults.add(status_t.NOMINAL_INVALID, self._nominal_problem)
        elif self._nominal is None:
            faults.add(status_t.NO_NOMINAL, "no nominal twist yet: zero nominal")
        else:
            message = self._nominal
            age, fresh = faults.age("nominal", message.utime, self.limits.nominal, status_t.NOMINAL_STALE)
            faults.status.nominal_age = age
            if fresh:
                nominal = np.array([message.v, message.w])
                clipped = np.clip(nominal, self.box.lo, self.box.hi)
                if not np.array_equal(clipped, nominal):
                    box = f"v {self.box.v}, w {self.box.w}"
                    faults.add(
                        status_t.NOMINAL_CLIPPED, f"nominal {nominal.tolist()} outside the box {box}: clipped"
                    )
                return clipped
        return np.zeros(2)

    def _pose_at(self, utime: int) -> np.ndarray:
        """The pose estimate (3,) at ``utime``: the history's, interpolated between the two around it
        (the oldest before the history, the latest after it)."""
        later = None
        for stamp, pose in reversed(self._poses):
            if stamp <= utime:
                if stamp == utime or later is None:
                    return pose
                fraction = (utime - stamp) / (later[0] - stamp)
                step = later[1] - pose
                step[2] = wrap_angle(float(step[2]))
                return pose + fraction * step
            later = (stamp, pose)
        return self._poses[0][1]


class _Faults:
    """One step's status under construction: its fault flags and their reasons."""

    def __init__(self, now: int, future: float):
        self.status = status_t()
        self.status.utime = self.now = now
        self.future = future
        self.reasons: list[str] = []

    def add(self, flag: int, reason: str) -> None:
        self.status.faults |= flag
        self.reasons.append(reason)

    def age(self, name: str, stamp: int, limit: float, stale: int) -> tuple[float, bool]:
        """The age (s) of a message stamped ``stamp``, and whether it is fresh (else ``stale`` is added)."""
        age = (self.now - stamp) / 1e6
        if age > limit:
            self.add(stale, f"{name} stale: {age:.3f} s > {limit:.3f} s")
        elif age < -self.future:
            self.add(stale, f"{name} stamped {-age:.3f} s in the future (clocks out of step?)")
        else:
            return age, True
        return age, False


def _fill_record(
    status: status_t, record: FilterRecord | None, bound: np.ndarray | None, delta: float
) -> None:
    """The filter's record in ``status`` (NaN value and gradient where the network was not queried)."""
    status.delta = delta
    if record is None:
        status.value, status.slack = math.nan, 0.0
        status.grad = [math.nan] * 3
        status.bound = [math.nan] * 2 if bound is None else bound.tolist()
        return
    status.value, status.slack = float(record.value), float(record.slack)
    status.grad = [float(g) for g in record.grad]
    status.bound = [float(b) for b in record.bound]
    status.bound_clipped, status.active, status.blocked = record.bound_clipped, record.active, record.blocked
    status.faulty_rays, status.turn = record.faulty_rays, record.turn


def record_of(status: status_t) -> FilterRecord:
    """The ``FilterRecord`` a status carries (for consumers that read the runtime's records)."""
    return FilterRecord(
        value=status.value, delta=status.delta, bound=np.array(status.bound), active=status.active,
        slack=status.slack, faulty_rays=status.faulty_rays, bound_clipped=status.bound_clipped,
        turn=status.turn, blocked=status.blocked, grad=np.array(status.grad),
    )  # fmt: skip
