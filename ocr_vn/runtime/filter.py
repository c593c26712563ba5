"""The OCR safety filter (paper eq. 15; docs/export.md): nominal twist when safe, the QP otherwise.

With V_psi queried at x_r (the pose relative to where the latest scan was taken), the filter
passes the nominal twist when V_psi > delta and otherwise returns the exact solution of the QP of
eq. 16 (``solve_filter_qp``). Modes: ``ocr`` (estimated disturbance bound, calibrated delta),
``ocr_no_de`` (bound fixed at zero), ``ocr_no_cal`` (delta = 0).

Objectives (``OBJECTIVES``): which of the safe twists the QP picks. The constraint of eq. 16,
and so the safety argument, is the same for all of them.

- ``paper``: the nearest safe twist, ||omega - omega_nom||^2 (eq. 16 as published).
- ``weighted``: k_v (v - v_nom)^2 + k_w (w - w_nom)^2 with k_v > k_w by default
  (``DEFAULT_WEIGHTS``), so the filter turns before it brakes. A minimum-deviation QP in front of
  an obstacle mostly brakes, and its solutions have stable equilibria on the boundary of the safe
  set (Reis, Aguiar and Tabuada 2021, "Control Barrier Function based Quadratic Programs
  Introduce Undesirable Asymptotically Stable Equilibria"): the robot stops and the nominal
  planner keeps asking to drive on.
- ``turn``: ``weighted`` plus a tie-break (``TieBreak``, ``tie_break_nominal``). Head-on, dV/dtheta
  is about zero, so turning does not help the constraint and no weight makes the QP turn: where
  the nominal drives nearly straight into the constraint, the QP is solved for the nominal with a
  turn to one side, chosen by the sign of dV/dtheta or by the freer side of the scan, and kept
  until the filter lets the nominal through again (so it does not dither between sides).

Whatever the objective, where no twist in the box meets the constraint and the QP turns in place
(it spends slack and goes to a corner of the box: the least v, and a w with the sign of
dV/dtheta), the filter holds the turning direction it took first (``hold_turn``) until the
constraint can be met again, the QP drives, or the nominal passes. Next to a maximum of V over
the heading, dV/dtheta changes sign with every overshoot, and the corner's w flips between
+w_max and -w_max: a command a trunk with a yaw lag follows late, so a legged robot turns back
and forth in place (docs/decisions/deadlock.md). Held, it turns one way until it faces where V rises.

A robot that follows its commands late (a legged trunk's rate limits and yaw lag) has moved on
by the time a command acts, so with a ``lead`` the filter reads V and solves the QP at the pose it
predicts for then, repeating the last stretch of motion (``MotionLead``).

With a ``speed_limit`` (``SpeedLimit``), the QP's box has a forward speed no higher than the
nominal's (a share of it, and never under a floor that leaves room for an escape): the filter then
only brakes and steers, as an operator expects of a safety layer, instead of driving along a wall
faster than it was asked (docs/decisions/speed-limit.md).

Among people or other moving obstacles, an ``obstacle_speed`` (``ocr_vn.runtime.obstacle_motion``:
a configured bound, or an estimate from consecutive scans) is added to the bound's dbar_xy before
the network reads it: relative to an obstacle moving at speed s, the robot moves as it would among
still obstacles under a further translational disturbance of at most s. The sum is clipped to the
trained range like the estimator's bound, and the record says so (``bound_clipped``).

Whatever the objective, a stall detector (``StallDetector``) marks the record ``blocked`` when
the filter has held the robot under a crawl for a while although the nominal asks to drive, so a
planner can react (replan, back off) instead of waiting.

Sensor faults never stop the control loop. A NaN, infinite or negative reading is not a miss (a
ray that hits nothing already reads the maximum range): it is read as the minimum range, so the
filter intervenes rather than trusts it. A scan of the wrong length, or one older than
``max_scan_age``, is replaced by a scan of minimum ranges. Each fault is counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocr_vn.runtime.estimator import DisturbanceEstimator
from ocr_vn.runtime.lead import MotionLead
from ocr_vn.runtime.obstacle_motion import ObstacleSpeed
from ocr_vn.runtime.qp import check_weights, constraint_one, solve_one_robot, tie_break_one
from ocr_vn.runtime.value_function import ValueFunction
from ocr_vn.spec import ControlBox
from ocr_vn.utils import wrap_angle

MODES = ("ocr", "ocr_no_de", "ocr_no_cal")
OBJECTIVES = ("paper", "weighted", "turn")
TURN_SIDES = ("gradient", "scan")
DEFAULT_WEIGHTS = (10.0, 1.0)  # (k_v (m/s)^-2, k_w (rad/s)^-2): a v change costs 10 times a w change


@dataclass(frozen=True)
class TieBreak:
    """The ``turn`` objective's tie-break (see ``ocr_vn.runtime.qp.tie_break_nominal``).

    Attributes:
        opposed_angle: rad; it fires when the nominal's planar motion lies within this angle of
            -(dV/dx, dV/dy) and the nominal violates the constraint.
        turn_rate: rad/s, the least turn rate the modified nominal asks for (the QP may give less).
        side: which rule picks the side first: ``gradient`` (the sign of dV/dtheta, the turn that
            raises V) or ``scan`` (the front quarter, left or right of the heading, with the
            larger mean range); the other decides when the first cannot, then left.
        gradient_tolerance: m/rad; ``|dV/dtheta|`` at or below it expresses no preference.
        scan_tolerance: m; mean ranges of the two quarters closer than this express none.
    """

    opposed_angle: float = math.pi / 6
    turn_rate: float = math.pi / 4
    side: str = "gradient"
    gradient_tolerance: float = 1e-2
    scan_tolerance: float = 0.05

    def __post_init__(self) -> None:
        if self.side not in TURN_SIDES:
            raise ValueError(f"tie-break side {self.side!r} not found; available: {TURN_SIDES}")
        if not 0 <= self.opposed_angle <= math.pi / 2:
            raise ValueError(f"opposed_angle must lie in [0, pi/2] rad, got {self.opposed_angle}")
        if not self.turn_rate > 0:
            raise ValueError(f"turn_rate must be positive (rad/s), got {self.turn_rate}")
        if not (self.gradient_tolerance >= 0 and self.scan_tolerance >= 0):
            raise ValueError(
                f"tolerances must be >= 0, got gradient_tolerance={self.gradient_tolerance}, "
                f"scan_tolerance={self.scan_tolerance}"
            )


@dataclass(frozen=True)
class Objective:
    """Which of the safe twists the QP picks (module docstring); eq. 16's constraint is the same for all.

    Attributes:
        weights: (k_v, k_w) of the deviation cost k_v (v - v_nom)^2 + k_w (w - w_nom)^2; None is
            eq. 16's unweighted ||omega - omega_nom||^2.
        tie_break: turn to one side where the nominal drives head-on into the constraint; None: never.
    """

    weights: tuple[float, float] | None = None
    tie_break: TieBreak | None = None

    def __post_init__(self) -> None:
        if self.weights is not None:
            object.__setattr__(self, "weights", check_weights(tuple(self.weights)))

    @property
    def name(self) -> str:
        """``paper``, ``weighted`` or ``turn`` (the tie-break's objective, weighted or not)."""
        return "turn" if self.tie_break is not None else ("paper" if self.weights is None else "weighted")

    @classmethod
    def named(
        cls, name: str, weights: tuple[float, float] = DEFAULT_WEIGHTS, tie_break: TieBreak | None = None
    ) -> Objective:
        """The objective of ``OBJECTIVES`` called ``name``: ``weighted`` and ``turn`` with ``weights``,
        ``turn`` with ``tie_break`` (None: ``TieBreak()``); ``paper`` takes neither."""
        if name not in OBJECTIVES:
            raise ValueError(f"filter objective {name!r} not found; available objectives: {OBJECTIVES}")
        return {
            "paper": lambda: cls(),
            "weighted": lambda: cls(weights),
            "turn": lambda: cls(weights, tie_break or TieBreak()),
        }[name]()


@dataclass(frozen=True)
class SpeedLimit:
    """The most forward speed an intervention may command: ``max(share * v_nom, floor)`` (m/s).

    The QP of eq. 16 then runs over the box with that upper v (never above the box's own). Its
    constraint is unchanged, so where no slower twist meets it the QP spends slack, as it does
    where the box cannot.

    Attributes:
        share: of the nominal forward speed; 1 never drives faster than asked.
        floor: m/s, the limit however slow the nominal: a nominal that turns in place (v = 0) still
            lets the filter creep away from a wall.
    """

    share: float = 1.0
    floor: float = 0.2

    def __post_init__(self) -> None:
        for name in ("share", "floor"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"speed limit {name} must be a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"speed limit {name} must be >= 0, got {value}")

    def upper(self, nominal_speed: float, lowest: float, highest: float) -> float:
        """The QP's upper v (m/s) for a nominal forward speed, inside the box's [lowest, highest]."""
        return min(max(self.share * nominal_speed, self.floor, lowest), highest)


@dataclass(frozen=True)
class StallDetector:
    """When a record says ``blocked``: the filter holds the robot still while the nominal asks to drive.

    Attributes:
        seconds: s the condition must hold without a break, whatever the control rate (counted in
            the filter's control periods, at least one).
        speed: m/s; the filtered v is under it...
        nominal_speed: m/s; ...while the nominal v is above it, and the QP is active.
    """

    seconds: float = 1.0
    speed: float = 0.05
    nominal_speed: float = 0.5

    def __post_init__(self) -> None:
        if not (isinstance(self.seconds, (int, float)) and math.isfinite(self.seconds) and self.seconds > 0):
            raise ValueError(f"stall seconds must be a positive time in s, got {self.seconds!r}")
        if not 0 <= self.speed <= self.nominal_speed:
            raise ValueError(
                f"stall speeds must satisfy 0 <= speed <= nominal_speed (m/s), got {self.speed} "
                f"and {self.nominal_speed}"
            )

    def steps(self, control_period: float) -> int:
        """Control periods of ``control_period`` s that make ``seconds`` (rounded, at least one)."""
        return max(1, round(self.seconds / control_period))


@dataclass(frozen=True)
class FilterRecord:
    """Why the filter did what it did at one step.

    Attributes:
        value: V_psi at x_r (m).
        delta: the level it was compared with (m).
        bound: (2,) the disturbance bound fed to the network and the QP.
        active: whether the QP replaced the nominal twist.
        slack: the QP's slack (0 when inactive).
        faulty_rays: readings treated as faults at this step (all of them for a bad or stale scan).
        bound_clipped: whether the bound (with the obstacle speed) was clipped to the trained range.
        turn: the tie-break's side at this step: +1 left, -1 right, 0 when it did not fire.
        blocked: the stall detector's verdict (see ``StallDetector``).
        grad: (3,) dV_psi/dx_r at x_r (1, 1, m/rad), what the QP's constraint was built from.
        obstacle_speed: m/s, the obstacles' speed added to dbar_xy (0 without ``obstacle_speed``).
    """

    value: float
    delta: float
    bound: np.ndarray
    active: bool
    slack: float
    faulty_rays: int
    bound_clipped: bool
    turn: int
    blocked: bool
    grad: np.ndarray
    obstacle_speed: float = 0.0


@dataclass
class FaultCounts:
    """Sensor faults seen since the filter was made."""

    bad_readings: int = 0
    wrong_length_scans: int = 0
    stale_scans: int = 0
    steps: int = 0
    interventions: int = 0


@dataclass(frozen=True)
class Query:
    """What one step of ``SafetyFilter`` asks its value function, and keeps for its decision.

    Attributes:
        nominal: (2,) the nominal twist (v m/s, w rad/s).
        relative_state: (3,) x_r, moved ahead by the filter's lead where it has one.
        scan: (num_rays,) the cleaned scan (m).
        bound: (2,) the disturbance bound of this step.
        clipped: whether the bound (with the obstacle speed) was clipped to the trained range.
        faulty_rays: readings treated as faults.
        obstacle_speed: m/s, the obstacles' speed added to dbar_xy.
    """

    nominal: np.ndarray
    relative_state: np.ndarray
    scan: np.ndarray
    bound: np.ndarray
    clipped: bool
    faulty_rays: int
    obstacle_speed: float = 0.0


class SafetyFilter:
    """Filters nominal twists with a calibrated ``ValueFunction``.

    Args:
        value_function: the exported network with its metadata.
        mode: one of ``MODES``.
        estimator: the disturbance-bound estimator (mode ``ocr``); None uses the trained maximum.
        slack_weight: lambda of eq. 16 (paper 1e3).
        front_cone: full width (rad) of the cone of rays that count; readings outside it read as
            the maximum range (None: all rays).
        max_scan_age: scans older than this (s) count as stale.
        box: the twists the robot really tracks (inside the model's box), which the QP keeps
            to; None: the model's box. A smaller box than the values were solved for makes them
            slightly optimistic (the robot escapes more slowly than V assumes).
        delta: the level to compare V_psi with (m); None uses the calibrated one (a delta sweep
            overrides it; mode ``ocr_no_cal`` always uses 0).
        objective: an ``Objective``, or the name of one of ``OBJECTIVES`` with its defaults
            (``Objective.named``); ``paper`` is eq. 16 as published.
        stall: when records say ``blocked``; None is ``StallDetector()``.
        control_period: s between two calls (the stall detector counts its seconds in them).
        hold_turn: where the box cannot meet the constraint, keep turning the way the filter
            turned first (module docstring); False: the QP's corner at every step.
        lead: for a robot that follows its commands late, queries the value and solves the QP
            at the pose it predicts (``MotionLead``, fed the ``pose`` of each step); None: at x_r.
        speed_limit: caps an intervention's forward speed by the nominal's (``SpeedLimit``);
            None: the whole box (eq. 16 as published).
        obstacle_speed: the moving obstacles' speed to add to dbar_xy at each step
            (``ocr_vn.runtime.obstacle_motion``); None: the obstacles stand still.
    """

    def __init__(
        self,
        value_function: ValueFunction,
        mode: str = "ocr",
        estimator: DisturbanceEstimator | None = None,
        slack_weight: float = 1e3,
        front_cone: float | None = None,
        max_scan_age: float = 0.5,
        delta: float | None = None,
        objective: Objective | str = "paper",
        stall: StallDetector | None = None,
        box: ControlBox | None = None,
        hold_turn: bool = True,
        lead: MotionLead | None = None,
        speed_limit: SpeedLimit | None = None,
        control_period: float = 0.02,
        obstacle_speed: ObstacleSpeed | None = None,
    ):
        if mode not in MODES:
            raise ValueError(f"filter mode {mode!r} not found; available modes: {MODES}")
        if mode != "ocr_no_cal" and delta is None and value_function.delta is None:
            raise ValueError(f"mode {mode!r} needs a calibrated model (delta); use mode 'ocr_no_cal'")
        if not slack_weight > 0:
            raise ValueError(f"slack_weight must be positive, got {slack_weight}")
        if not control_period > 0:
            raise ValueError(f"control_period must be a positive time in s, got {control_period}")
        self.value_function = value_function
        self.mode = mode
        self.estimator = estimator
        self.slack_weight = float(slack_weight)
        self.max_scan_age = max_scan_age
        self.delta = 0.0 if mode == "ocr_no_cal" else float(value_function.delta if delta is None else delta)
        self.objective = Objective.named(objective) if isinstance(objective, str) else objective
        self.weights, self.tie_break = self.objective.weights, self.objective.tie_break
        self.stall = stall or StallDetector()
        self._stall_steps = self.stall.steps(control_period)
        self.lidar = value_function.spec.lidar
        box = value_function.spec.control if box is None else box
        if not value_function.spec.control.contains(box):
            raise ValueError(
                f"the robot's box v {box.v}, w {box.w} must lie inside the model's box "
                f"v {value_function.spec.control.v}, w {value_function.spec.control.w}"
            )
        self._box_lo, self._box_hi = box.lo.tolist(), box.hi.tolist()  # floats: one robot's QP
        self._weights = check_weights(self.weights)  # (k_v, k_w) as floats
        self._bound_lo = np.asarray(value_function.spec.disturbance_lo)
        self._bound_hi = np.asarray(value_function.spec.disturbance_hi)
        self._bearings = self.lidar.bearings()
        self._masked = None if front_cone is None else np.abs(self._bearings) > front_cone / 2
        self._zero_bound = np.clip(np.zeros(2), self._bound_lo, self._bound_hi)
        self._turn = 0  # the side the tie-break holds to while the QP stays active
        self.hold_turn = hold_turn
        self.lead = lead
        self.speed_limit = speed_limit
        self.obstacle_speed = obstacle_speed
        self._control_period = float(control_period)
        self._steps = 0  # control periods since the filter was made: the clock of the scans' times
        self._held = 0  # the turning direction held while the constraint cannot be met
        self._stalled = 0  # consecutive steps of the stall condition
        self.faults = FaultCounts()

    def clean_scan(self, scan: np.ndarray, age: float = 0.0) -> tuple[np.ndarray, int]:
        """The scan as the network should read it (num_rays,), and how many readings were faults."""
        lidar = self.lidar
        if (
            isinstance(scan, np.ndarray)
            and scan.dtype == np.float64
            and scan.shape == (lidar.num_rays,)
            and age <= self.max_scan_age
            # a NaN fails both comparisons, so this also checks finiteness
            and scan.min() >= lidar.min_range
            and scan.max() <= lidar.max_range
        ):
            # the usual scan: nothing to replace or clip
            cleaned = scan.copy()
            if self._masked is not None:
                cleaned[self._masked] = lidar.max_range
            return cleaned, 0
        scan = np.asarray(scan, dtype=np.float64)
        if scan.shape != (lidar.num_rays,):
            self.faults.wrong_length_scans += 1
            return np.full(lidar.num_rays, lidar.min_range), lidar.num_rays
        if age > self.max_scan_age:
            self.faults.stale_scans += 1
            return np.full(lidar.num_rays, lidar.min_range), lidar.num_rays
        bad = ~np.isfinite(scan) | (scan < 0)
        cleaned = np.clip(np.where(bad, lidar.min_range, scan), lidar.min_range, lidar.max_range)
        if self._masked is not None:
            cleaned[self._masked] = lidar.max_range
        count = int(bad.sum())
        self.faults.bad_readings += count
        return cleaned, count

    def disturbance_bound(
        self, pose: np.ndarray | None, applied_twist: np.ndarray | None
    ) -> tuple[np.ndarray, bool]:
        """The bound for this step: zero (ocr_no_de), the estimator's, or the trained maximum; the
        lead is fed ``pose`` too. Called once per control period (a step with no pose feeds
        neither: ``reset_history`` after such a gap)."""
        if self.lead is not None and pose is not None:
            self.lead.update(pose)
        if self.mode == "ocr_no_de":
            return self._zero_bound.copy(), False
        if self.estimator is None or pose is None:
            return self._bound_hi.copy(), False
        estimate = self.estimator.update(pose, applied_twist)
        return estimate.bound, estimate.clipped

    def reset_history(self) -> None:
        """Forgets the estimator's and the lead's poses (after a gap in the pose estimates, or a
        relocalisation): neither then describes the motion."""
        if self.estimator is not None:
            self.estimator.reset()
        if self.obstacle_speed is not None:
            self.obstacle_speed.reset()
        if self.lead is not None:
            self.lead.reset()

    def free_side(self, scan: np.ndarray, heading: float) -> int:
        """+1 when the front-left quarter of ``scan`` is freer than the front-right, -1 for the
        reverse, 0 when their mean ranges differ by at most the tie-break's ``scan_tolerance``.

        Args:
            scan: (num_rays,) cleaned ranges (m), bearings in the scan's frame.
            heading: the robot's heading in the scan's frame (rad), theta_r.
        """
        relative = wrap_angle(self._bearings - heading)
        left = scan[(relative > 0) & (relative <= math.pi / 2)]
        right = scan[(relative < 0) & (relative >= -math.pi / 2)]
        difference = float(left.mean() - right.mean()) if left.size and right.size else 0.0
        tolerance = self.tie_break.scan_tolerance if self.tie_break is not None else 0.0
        return 0 if abs(difference) <= tolerance else (1 if difference > 0 else -1)

    def _turn_side(self, grad: np.ndarray, scan: np.ndarray, heading: float) -> int:
        """The tie-break's side: the held one, else the first rule that decides, else left."""
        if self._turn:
            return self._turn
        g3 = float(grad[2])
        by_gradient = 0 if abs(g3) <= self.tie_break.gradient_tolerance else (1 if g3 > 0 else -1)
        by_scan = self.free_side(scan, heading)
        first, second = (
            (by_gradient, by_scan) if self.tie_break.side == "gradient" else (by_scan, by_gradient)
        )
        return first or second or 1

    def _held_turn(
        self,
        twist: tuple[float, float],
        slack: float,
        grad: list[float],
        theta: float,
        bound: list[float],
        hi: list[float],
    ) -> tuple[tuple[float, float], float]:
        """The QP's twist (v m/s, w rad/s) and slack with the held turning direction (``hold_turn``);
        every argument in plain floats, ``hi`` the upper corner of this step's box.

        Where some twist in the box meets eq. 16's constraint a . omega >= c, or the QP does not
        turn in place (v above the box's least), nothing is held. Otherwise the first direction is
        kept: a twist that turns the other way gets the box's extreme w on the held side instead,
        and the slack it needs.
        """
        a0, a1, c = constraint_one(grad, theta, bound)
        (lo0, lo1), (hi0, hi1) = self._box_lo, hi
        best = max(a0 * lo0, a0 * hi0) + max(a1 * lo1, a1 * hi1)  # a . omega at its best corner
        v, w = twist
        if best >= c or w == 0 or v > lo0:  # a robot that drives keeps the QP's turn
            self._held = 0
            return twist, slack
        side = 1 if w > 0 else -1
        if not self._held:
            self._held = side
        if side == self._held:
            return twist, slack
        w = hi1 if self._held > 0 else lo1
        return (v, w), max(slack, c - (a0 * v + a1 * w))

    def __call__(
        self,
        nominal: np.ndarray,
        relative_state: np.ndarray,
        scan: np.ndarray,
        scan_age: float = 0.0,
        pose: np.ndarray | None = None,
        applied_twist: np.ndarray | None = None,
    ) -> tuple[np.ndarray, FilterRecord]:
        """One control step.

        Args:
            nominal: (2,) the nominal twist (v m/s, w rad/s).
            relative_state: (3,) x_r, the pose relative to where ``scan`` was taken.
            scan: (num_rays,) the latest scan (m); faults are handled as the module says.
            scan_age: seconds since the scan was taken.
            pose: (3,) the pose estimate in a fixed frame, for the disturbance estimator and the lead.
            applied_twist: (2,) the twist applied since the previous step (None at the first).

        Returns:
            The twist to apply (2,) and the record of the decision.
        """
        query = self.query(nominal, relative_state, scan, scan_age, pose, applied_twist)
        value, grad = self.value_function(query.relative_state, query.bound, query.scan)
        return self.decide(query, value, grad)

    def query(
        self,
        nominal: np.ndarray,
        relative_state: np.ndarray,
        scan: np.ndarray,
        scan_age: float = 0.0,
        pose: np.ndarray | None = None,
        applied_twist: np.ndarray | None = None,
    ) -> Query:
        """The first part of a step (arguments as ``__call__``'s): the cleaned scan, this step's
        bound and x_r moved by the lead (the estimator and the lead are updated: once per control
        period), which the value function is then queried at."""
        nominal = np.asarray(nominal, dtype=np.float64)
        relative_state = np.asarray(relative_state, dtype=np.float64)
        if nominal.shape != (2,) or relative_state.shape != (3,):
            raise ValueError(
                f"expected nominal (2,) and relative_state (3,), got {nominal.shape} and "
                f"{relative_state.shape}"
            )
        cleaned, faulty = self.clean_scan(scan, scan_age)
        bound, clipped = self.disturbance_bound(pose, applied_twist)
        self._steps += 1
        speed = 0.0
        if self.obstacle_speed is not None and pose is not None:
            origin = scan_origin(np.asarray(pose, dtype=np.float64), relative_state)
            now = self._steps * self._control_period
            speed = float(self.obstacle_speed.update(cleaned, origin, now - scan_age))
            raised = bound[0] + speed
            bound = np.array([min(max(raised, self._bound_lo[0]), self._bound_hi[0]), bound[1]])
            clipped = clipped or raised > self._bound_hi[0]
        if self.lead is not None and pose is not None:
            relative_state = self.lead.advance(relative_state)
        return Query(nominal, relative_state, cleaned, bound, clipped, faulty, speed)

    def decide(self, query: Query, value: float, grad: np.ndarray) -> tuple[np.ndarray, FilterRecord]:
        """The last part of a step: the twist (2,) and record for ``query`` given V_psi (m) and
        dV_psi/dx_r (3,) there (from one query, or one row of a batch)."""
        nominal, relative_state, cleaned = query.nominal, query.relative_state, query.scan
        bound, clipped, faulty = query.bound, query.clipped, query.faulty_rays
        value, grad = float(value), np.array(grad, dtype=np.float64)
        self.faults.steps += 1
        if value > self.delta:
            self._turn = self._stalled = self._held = 0
            return nominal, FilterRecord(
                value=value, delta=self.delta, bound=bound, active=False, slack=0.0, faulty_rays=faulty,
                bound_clipped=clipped, turn=0, blocked=False, grad=grad, obstacle_speed=query.obstacle_speed,
            )  # fmt: skip
        target, turn = nominal, 0
        if self.tie_break is not None:
            turned, fires = tie_break_one(
                nominal.tolist(), grad.tolist(), float(relative_state[2]), np.asarray(bound).tolist(), 1,
                self.tie_break.turn_rate, self.tie_break.opposed_angle,
            )  # fmt: skip
            if fires:  # the side is looked up only here: it reads the scan
                turn = self._turn = self._turn_side(grad, cleaned, float(relative_state[2]))
                target = np.array([turned[0], turn * turned[1]])
        theta, grads, bounds = float(relative_state[2]), grad.tolist(), np.asarray(bound).tolist()
        if len(grads) != 3 or len(bounds) != 2:
            raise ValueError(
                f"expected dV/dx_r (3,) and a bound (2,), got {grad.shape} and {np.shape(bound)}"
            )
        hi = self._box_hi
        if self.speed_limit is not None:
            hi = [self.speed_limit.upper(float(nominal[0]), self._box_lo[0], hi[0]), hi[1]]
        costs = (self.slack_weight, self._weights)
        twist, slack = solve_one_robot(target.tolist(), grads, theta, bounds, self._box_lo, hi, *costs)
        if self.hold_turn:
            twist, slack = self._held_turn(twist, slack, grads, theta, bounds, hi)
        twist = np.array(twist)
        self.faults.interventions += 1
        stalled = twist[0] < self.stall.speed and nominal[0] > self.stall.nominal_speed
        self._stalled = self._stalled + 1 if stalled else 0
        blocked = self._stalled >= self._stall_steps
        return twist, FilterRecord(
            value=value, delta=self.delta, bound=bound, active=True, slack=float(slack), faulty_rays=faulty,
            bound_clipped=clipped, turn=turn, blocked=blocked, grad=grad, obstacle_speed=query.obstacle_speed,
        )  # fmt: skip


def scan_origin(pose: np.ndarray, relative_state: np.ndarray) -> np.ndarray:
    """(3,) the pose (world frame) a scan was taken at, from the pose now (3,) and x_r (3,), the
    pose now in the scan's frame: the inverse of ``ocr_vn.utils.to_origin_frame``."""
    theta = float(pose[2] - relative_state[2])
    c, s = math.cos(theta), math.sin(theta)
    x, y = float(relative_state[0]), float(relative_state[1])
    return np.array([pose[0] - (c * x - s * y), pose[1] - (s * x + c * y), theta])
