"""What the harness's parts exchange: an episode's spec, a step, a result, and the interfaces of a
scene, a low-level policy, a planner and a filter (docs/benchmark.md).

Everything in ``sim`` imports this module and it imports nothing of ``sim`` but the arena, the
movers and the filter settings, so the imports run one way: types -> robots, planners, filters ->
episode -> viz, benchmark, apps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import mujoco
import numpy as np

from ocr_vn.runtime import FilterRecord
from ocr_vn.runtime.filter import OBJECTIVES, SpeedLimit
from sim.arena import SceneSpec
from sim.filter_settings import FilterSettings
from sim.movers import Mover

OUTCOMES = ("success", "collision", "fall", "timeout")


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the scene's condition, the controller and the filter.

    Attributes:
        obstacles: (n, 3) circles (cx, cy, r) m.
        payload: kg; friction: mu (paper Table V).
        planner: a ``sim.planners.PLANNERS`` name; policy: a ``sim.robots.POLICIES`` name.
        filter: a ``sim.filters.FILTERS`` name (the names are checked when the episode is built).
        start: (3,) pose; goal: (2,) m; goal_radius: m; timeout: s.
        control_period, scan_period, sim_dt: s.
        pose_noise: standard deviation of the pose estimate's error (m, m, rad).
        robot_radius: m, the disc of the failure function and the clearance.
        oracle_bound: (m/s, rad/s) the bound of ``oracle_fixed``'s exact grid.
        walls: half-size (m) of a walled square arena, or None.
        seed: for the planner's sampling and the pose noise.
        objective: the filter QP's choice among safe twists, one of ``ocr_vn.runtime.filter.OBJECTIVES``
            ("paper": eq. 16's minimum deviation); OCR and the oracles pass it to ``SafetyFilter``.
        delta: overrides the OCR filter's calibrated level (m) where the filter takes one.
        speed_limit: caps the forward speed of OCR's and the oracles' interventions by the
            nominal's (``ocr_vn.runtime.SpeedLimit``); None: the whole box.
        filter_settings: the filters' tuned constants (QP weights, tie-break, stall detector,
            lead, the oracle's margin and lattice, the CBF's gain, margin and lead).
        movers: the obstacles that move (``sim.movers``), seen by the LiDAR and counted in
            collisions and the clearance like the others.
        boxes, patches, bumps, bumps_seed: the scene's box obstacles, floor patches and rough
            floor (``sim.arena.SceneSpec``).
        pushes: lateral impulses on the robot, (time s, impulse N s; positive to the robot's left),
            each spread over ``sim.episode.PUSH_DURATION``.
        abs_dir: the trained ABS baseline's folder (``sim.abs_baseline``), which the ``ABS``
            planner and the ``abs`` filter read; None: none (they refuse to build).
    """

    obstacles: np.ndarray
    payload: float = 0.0
    friction: float = 1.0
    planner: str = "NVE"
    policy: str = "agile"
    filter: str = "none"
    start: tuple[float, float, float] = (-5.0, 0.0, 0.0)
    goal: tuple[float, float] = (5.0, 0.0)
    goal_radius: float = 0.5
    timeout: float = 60.0
    control_period: float = 0.02
    scan_period: float = 0.1
    sim_dt: float = 0.002
    pose_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    robot_radius: float = 0.3
    oracle_bound: tuple[float, float] = (0.3, 0.5)
    walls: float | None = None
    seed: int = 0
    objective: str = "paper"
    delta: float | None = None
    speed_limit: SpeedLimit | None = None
    filter_settings: FilterSettings = FilterSettings()
    movers: tuple[Mover, ...] = ()
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    patches: tuple[tuple[float, float, float, float, float], ...] = ()
    bumps: float = 0.0
    bumps_seed: int = 0
    pushes: tuple[tuple[float, float], ...] = ()
    abs_dir: str | None = None

    def __post_init__(self) -> None:
        for push in self.pushes:
            if len(push) != 2 or not (math.isfinite(push[0]) and push[0] >= 0 and math.isfinite(push[1])):
                raise ValueError(f"a push is (time s >= 0, impulse N s), got {tuple(push)}")
        if self.scan_period < self.control_period:
            raise ValueError(
                f"scan_period {self.scan_period} s must be at least control_period {self.control_period} s"
            )
        if self.objective not in OBJECTIVES:
            raise ValueError(f"filter objective {self.objective!r} not found; available: {OBJECTIVES}")
        if self.delta is not None and not math.isfinite(self.delta):
            raise ValueError(f"delta must be a finite level in m or None, got {self.delta}")


@dataclass(frozen=True)
class Observation:
    """What a filter may use at one control step (never the simulator's truth).

    Attributes:
        relative_state: (3,) the pose estimate relative to where the scan was taken.
        scan: (num_rays,) the latest scan (m).
        scan_age: s since the scan.
        pose: (3,) the pose estimate in the world frame.
        applied_twist: (2,) the twist applied since the previous step (None at the first).
    """

    relative_state: np.ndarray
    scan: np.ndarray
    scan_age: float
    pose: np.ndarray
    applied_twist: np.ndarray | None


class Decision(NamedTuple):
    """A filter's answer at one control step.

    Attributes:
        twist: (2,) the twist to apply (v m/s, w rad/s).
        active: whether the filter replaced the nominal twist.
        record: why, for filters that keep a ``FilterRecord`` (the OCR modes, the oracles); None
            for the others.
    """

    twist: np.ndarray
    active: bool
    record: FilterRecord | None = None


@dataclass(frozen=True)
class Step:
    """One control step: the fields of ``EpisodeResult`` for one step (see there), with the true
    ``position`` (2,) m and world-frame ``velocity`` (3,) (vx m/s, vy m/s, yaw rate rad/s) after
    the step in place of the clearance
    and the speed there (both taken for all the steps at once when the episode ends), and
    ``scan_age`` (s, how old the scan the filter read was); ``qpos`` (nq,) is None for a robot
    that is not articulated, ``movers`` (m, 3) None in a scene without movers."""

    pose: np.ndarray
    nominal: np.ndarray
    applied: np.ndarray
    active: bool
    position: np.ndarray
    velocity: np.ndarray
    scan: np.ndarray
    scan_pose: np.ndarray
    scan_age: float
    record: FilterRecord | None
    outcome: str | None
    qpos: np.ndarray | None = None
    movers: np.ndarray | None = None


@dataclass
class EpisodeResult:
    """What happened, step by step (T control steps) and in summary.

    These names are what video and log writers read; keep them stable.

    Attributes:
        outcome: one of ``OUTCOMES``.
        duration: s, T control periods.
        poses: (T, 3) the true pose (m, m, rad) at the start of each step.
        nominal: (T, 2) the nominal twist (v m/s, w rad/s).
        applied: (T, 2) the filter's twist, sent to the low-level controller.
        active: (T,) bool, whether the filter replaced the nominal twist.
        clearance: (T,) m, the robot disc's distance to the nearest obstacle after the step.
        speed: (T,) m/s, the planar speed after the step.
        scans: (T, num_rays) m, the latest scan at each step.
        scan_poses: (T, 3) the pose estimate the scan was taken at.
        records: the filter's ``FilterRecord`` of every step (V_psi or the exact V as ``value``,
            ``delta``, ``bound``, ``slack``, ``bound_clipped``, ...); empty for ``none`` and ``cbf``.
        delta: m, the level the filter compared V with (None for filters without one).
        metrics: ``sim.episode.episode_metrics``.
        qpos: (T, nq) the scene's generalized coordinates (MuJoCo ``qpos``) at the start of each
            step, for an articulated robot (``sim.robots.PolicyKind.articulated``; the Go1: trunk
            position m, trunk quaternion (w, x, y, z), 12 joint angles rad, nq = 19), which the
            video and the log replay; None for the disc, whose pose places all of it.
        movers: (T, m, 3) each mover's (x m, y m, yaw rad) during each step, NaN while hidden (the
            box before its drop); None in a scene without movers.
    """

    outcome: str
    duration: float
    poses: np.ndarray
    nominal: np.ndarray
    applied: np.ndarray
    active: np.ndarray
    clearance: np.ndarray
    speed: np.ndarray
    scans: np.ndarray
    scan_poses: np.ndarray
    records: list[FilterRecord] = field(default_factory=list)
    delta: float | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    qpos: np.ndarray | None = None
    movers: np.ndarray | None = None

    @property
    def bounds(self) -> np.ndarray | None:
        """(T, 2) the disturbance bounds the filter used (None for filters without records)."""
        return np.array([r.bound for r in self.records]) if self.records else None


class Scene(Protocol):
    """A compiled MuJoCo scene of one robot in one arena (``sim.robots``)."""

    spec: SceneSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    robot_body: int  # the body the LiDAR's rays ignore

    @property
    def pose(self) -> np.ndarray:
        """(3,) the true planar pose (x m, y m, yaw rad in [-pi, pi))."""

    @property
    def velocity(self) -> np.ndarray:
        """(3,) world-frame (vx m/s, vy m/s, yaw rate rad/s), a new array (a step keeps it)."""

    @property
    def lidar_height(self) -> float:
        """z (m) of the LiDAR's ray origins now."""

    def in_collision(self) -> bool:
        """Whether the robot touches an obstacle or a wall."""

    def fallen(self) -> bool:
        """Whether a legged robot has fallen (never for the disc)."""


class LowLevelPolicy(Protocol):
    """Follows a twist command through the robot's actuators.

    ``step`` and ``step_many`` are one implementation: a class's kernel is either its batch
    (``step`` is ``step_many`` of one) or its lone robot (``step_many`` a loop of ``step``), so an
    episode run alone and in lockstep moves through the same arithmetic.
    """

    def step(self, twist: np.ndarray) -> None:
        """Follows ``twist`` (2,) (v m/s, w rad/s) for one control period of physics."""

    @classmethod
    def step_many(cls, policies: Sequence[LowLevelPolicy], twists: np.ndarray) -> None:
        """Each of ``policies`` (all of this class) follows its row of ``twists`` (R, 2) for one
        control period."""

    @property
    def pose_estimate(self) -> np.ndarray | None:
        """(3,) the planar pose (x m, y m, yaw rad) the robot's own state estimate gives, which the
        planner and the filter then read; None: they read the true pose (plus ``pose_noise``)."""


class Planner(Protocol):
    """A nominal controller: it knows nothing of the filter (``sim.planners``)."""

    def __call__(self, pose: np.ndarray, scan: np.ndarray, scan_pose: np.ndarray | None = None) -> np.ndarray:
        """(2,) the nominal twist (v m/s, w rad/s) from the pose estimate (3,) now and the latest
        scan, taken at the pose estimate ``scan_pose`` (3,) (None: at ``pose``)."""


class Filter(Protocol):
    """A safety filter (``sim.filters``).

    ``__call__`` and ``decide_many`` are one implementation, as ``LowLevelPolicy``'s ``step`` and
    ``step_many`` are: a class whose kernel is a batch (one network query for many episodes)
    answers a call as a batch of one, and one whose kernel is a lone episode loops.

    Attributes:
        delta: m, the level it compares the value with (None for filters without one).
    """

    delta: float | None

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        """The decision for the nominal twist (2,) given what the robot observes."""

    @classmethod
    def decide_many(
        cls, filters: Sequence[Filter], nominals: Sequence[np.ndarray], observations: Sequence[Observation]
    ) -> list[Decision]:
        """The decisions of ``filters`` (all of this class, one per episode) at one step."""
