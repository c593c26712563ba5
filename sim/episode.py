"""One episode in MuJoCo (paper section VI-D; SPEC section 10), and ``python -m sim.episode``.

``Episode.step`` is the one control step that the benchmark's episodes (``run_episode``) and the
viewer's teleoperation (``sim.teleop``) share: the pose estimate (truth plus optional noise); a
scan every scan period; the nominal twist (the planner's, or the one given, as the keyboard's);
the filter's twist from x_r (the pose relative to where the scan was taken), the scan, its age
and the estimated disturbance bound; the low-level controller for one control period of physics.
An episode ends on a MuJoCo contact between the robot and an obstacle (collision), a legged
robot's fall, within ``goal_radius`` of the goal (success), or at the timeout.

The planner, the low-level policy (which brings its own scene) and the filter come from the
registries ``sim.planners.PLANNERS``, ``sim.policies.POLICIES`` and ``sim.filters.FILTERS``; the
LiDAR and the control box are the loaded model's (``ValueFunction.spec``), or the contract's
defaults without a model.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from data.failure import signed_distance
from data.geometry import to_origin_frame
from ocr_vn.runtime import FilterRecord, ValueFunction
from ocr_vn.runtime.filter import OBJECTIVES
from ocr_vn.spec import DeploymentSpec
from sim.filters import FilterContext, Observation, filter_kind
from sim.lidar import MujocoLidar
from sim.oracle import OracleGrids
from sim.planners import planner_kind
from sim.policies import policy
from sim.scene import SceneSpec, sample_obstacles

log = logging.getLogger(__name__)
OUTCOMES = ("success", "collision", "fall", "timeout")
STALL_SPEED = 0.05  # m/s: slower than this counts as stopped ...
STALL_NOMINAL = 0.5  # m/s: ... while the nominal twist asks for more than this


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the scene's condition, the controller and the filter.

    Attributes:
        obstacles: (n, 3) circles (cx, cy, r) m.
        payload: kg; friction: mu (paper Table V).
        planner: a ``sim.planners.PLANNERS`` name; policy: a ``sim.policies.POLICIES`` name.
        filter: a ``sim.filters.FILTERS`` name.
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

    def __post_init__(self) -> None:
        planner_kind(self.planner)
        policy(self.policy)
        filter_kind(self.filter)
        if self.scan_period < self.control_period:
            raise ValueError(
                f"scan_period {self.scan_period} s must be at least control_period {self.control_period} s"
            )
        if self.objective not in OBJECTIVES:
            raise ValueError(f"filter objective {self.objective!r} not found; available: {OBJECTIVES}")
        if self.delta is not None and not math.isfinite(self.delta):
            raise ValueError(f"delta must be a finite level in m or None, got {self.delta}")

    def scene_spec(self) -> SceneSpec:
        """The scene this episode runs in."""
        return SceneSpec(
            self.obstacles,
            self.robot_radius,
            self.payload,
            self.friction,
            self.start,
            self.sim_dt,
            self.walls,
        )


@dataclass(frozen=True)
class Step:
    """One control step: the fields of ``EpisodeResult`` for one step (see there), and ``scan_age``
    (s, how old the scan the filter read was)."""

    pose: np.ndarray
    nominal: np.ndarray
    applied: np.ndarray
    active: bool
    clearance: float
    speed: float
    scan: np.ndarray
    scan_pose: np.ndarray
    scan_age: float
    record: FilterRecord | None
    outcome: str | None


class Episode:
    """One episode's scene, LiDAR, planner, filter and low-level controller, stepped by ``step``.

    Args:
        spec: the episode.
        value_function: the exported model (its LiDAR and box are used); None: the defaults.
        grids: the oracle's exact grids, shared across the episodes of a scene; None: a new
            memory-only cache.
    """

    def __init__(
        self, spec: EpisodeSpec, value_function: ValueFunction | None = None, grids: OracleGrids | None = None
    ):
        self.spec = spec
        deployment = DeploymentSpec() if value_function is None else value_function.spec
        low_level = policy(spec.policy)
        box = deployment.control if low_level.box is None else low_level.box
        if not deployment.control.contains(box):
            raise ValueError(
                f"policy {spec.policy!r} tracks the box v {box.v}, w {box.w}, which the model's box "
                f"v {deployment.control.v}, w {deployment.control.w} does not contain"
            )
        # the planner, the filters' QP and the oracle's grid use the twists the robot really tracks
        self.deployment = replace(deployment, control=box)
        self.scene = low_level.build_scene(spec.scene_spec())
        self.controller = low_level.make_controller(self.scene, spec.control_period)
        self.lidar = MujocoLidar(self.scene, self.deployment.lidar)
        self.planner = planner_kind(spec.planner).build(spec, self.deployment)
        grids = OracleGrids() if grids is None else grids
        self.filter = filter_kind(spec.filter).build(
            FilterContext(spec, self.deployment, value_function, grids)
        )
        self.goal = np.asarray(spec.goal, dtype=float)
        self.index = 0
        self._rng = np.random.default_rng([spec.seed, 7])
        self._scan_every = max(1, round(spec.scan_period / spec.control_period))
        self._previous: np.ndarray | None = None

    def step(self, nominal: np.ndarray | None = None) -> Step:
        """Advances one control period.

        Args:
            nominal: (2,) the nominal twist (v m/s, w rad/s); None asks the episode's planner.

        Returns:
            The step, with ``outcome`` "collision", "fall" or "success" when it ends the episode
            (None otherwise; the caller decides what a timeout is).
        """
        spec, scene = self.spec, self.scene
        true_pose = scene.pose
        pose = true_pose + self._rng.normal(0.0, 1.0, 3) * np.asarray(spec.pose_noise)
        if self.index % self._scan_every == 0:
            self._scan, self._scan_pose, self._scan_index = self.lidar.scan(), pose, self.index
        if nominal is None:
            nominal = self.planner(pose, self._scan)
        age = (self.index - self._scan_index) * spec.control_period
        observation = Observation(
            to_origin_frame(pose, self._scan_pose), self._scan, age, pose, true_pose, self._previous
        )
        records = len(self.filter.records)
        twist, active = self.filter(np.asarray(nominal, dtype=float), observation)
        self.controller.step(twist)
        self._previous, self.index = twist, self.index + 1
        outcome = None
        if scene.in_collision():
            outcome = "collision"
        elif scene.fallen():
            outcome = "fall"
        elif np.hypot(*(scene.pose[:2] - self.goal)) < spec.goal_radius:
            outcome = "success"
        return Step(
            pose=true_pose,
            nominal=np.asarray(nominal, dtype=float),
            applied=np.asarray(twist, dtype=float),
            active=bool(active),
            clearance=float(signed_distance(scene.pose[:2], spec.obstacles, spec.robot_radius)),
            speed=float(np.hypot(*scene.velocity[:2])),
            scan=self._scan,
            scan_pose=self._scan_pose,
            scan_age=age,
            record=self.filter.records[-1] if len(self.filter.records) > records else None,
            outcome=outcome,
        )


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
        metrics: ``episode_metrics``.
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

    @property
    def bounds(self) -> np.ndarray | None:
        """(T, 2) the disturbance bounds the filter used (None for filters without records)."""
        return np.array([r.bound for r in self.records]) if self.records else None


def run_episode(
    spec: EpisodeSpec, value_function: ValueFunction | None = None, grids: OracleGrids | None = None
) -> EpisodeResult:
    """Runs one episode to its end; deterministic for a given spec (see ``Episode`` for the args)."""
    episode = Episode(spec, value_function, grids)
    steps, outcome = [], "timeout"
    for _ in range(int(round(spec.timeout / spec.control_period))):
        steps.append(episode.step())
        if steps[-1].outcome is not None:
            outcome = steps[-1].outcome
            break
    result = EpisodeResult(
        outcome=outcome,
        duration=len(steps) * spec.control_period,
        **{
            name: np.array([getattr(s, key) for s in steps]).reshape(len(steps), *shape)
            for name, key, shape in (
                ("poses", "pose", (3,)),
                ("nominal", "nominal", (2,)),
                ("applied", "applied", (2,)),
                ("active", "active", ()),
                ("clearance", "clearance", ()),
                ("speed", "speed", ()),
                ("scans", "scan", (episode.deployment.lidar.num_rays,)),
                ("scan_poses", "scan_pose", (3,)),
            )
        },
        records=list(episode.filter.records),
        delta=episode.filter.delta,
    )
    result.metrics = episode_metrics(result, spec.control_period)
    return result


def episode_metrics(result: EpisodeResult, control_period: float) -> dict[str, float]:
    """One trial's numbers (paper VI-C, and what HMN and the deadlock analysis need).

    Returns:
        v_bar: m/s, path length over duration. r_bar: the filter's activation rate.
        q_bar: m, the trial's minimum clearance to the obstacle set (the benchmark averages it
            over successful trials). stall: the fraction of steps slower than ``STALL_SPEED``
            while the nominal asks for more than ``STALL_NOMINAL``. first_intervention: s, the
            time of the first active step (NaN: none). deviation: mean ||u - u_nom|| over the
            active steps, in the QP's own (m/s, rad/s) metric (NaN: none). clipped: the fraction
            of steps whose disturbance bound was clipped to the trained range (NaN: no records).
    """
    steps = len(result.active)
    path = np.hypot(*np.diff(result.poses[:, :2], axis=0).T).sum() if steps > 1 else 0.0
    active = np.asarray(result.active, dtype=bool)
    nan = float("nan")
    stalled = (result.speed < STALL_SPEED) & (result.nominal[:, 0] > STALL_NOMINAL) if steps else active
    return {
        "v_bar": float(path / max(result.duration, control_period)),
        "r_bar": float(np.mean(active)) if steps else 0.0,
        "q_bar": float(np.min(result.clearance)) if steps else nan,
        "stall": float(np.mean(stalled)) if steps else 0.0,
        "first_intervention": float(np.argmax(active) * control_period) if active.any() else nan,
        "deviation": (
            float(np.mean(np.hypot(*(result.applied - result.nominal)[active].T))) if active.any() else nan
        ),
        "clipped": float(np.mean([r.bound_clipped for r in result.records])) if result.records else nan,
    }


def plot_episode(spec: EpisodeSpec, result: EpisodeResult, path: Path) -> None:
    """Top-down view in the style of the paper's Fig. 4: green where nominal, red where filtered."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    fig = Figure(figsize=(8, 4.5))
    ax = fig.subplots()
    for cx, cy, r in np.asarray(spec.obstacles):
        ax.add_patch(Circle((cx, cy), r, color="0.4"))
        ax.add_patch(Circle((cx, cy), r + spec.robot_radius, fill=False, ls=":", color="0.4"))
    xy = result.poses[:, :2]
    for i in range(len(xy) - 1):
        ax.plot(xy[i : i + 2, 0], xy[i : i + 2, 1], color="r" if result.active[i] else "g", lw=2)
    ax.plot(*spec.start[:2], "ko")
    ax.add_patch(Circle(spec.goal, spec.goal_radius, fill=False, color="b"))
    ax.set_aspect("equal")
    ax.set_xlim(-6, 6)
    ax.set_ylim(-3.5, 3.5)
    ax.set_title(
        f"{spec.planner}/{spec.policy} + {spec.filter}: {result.outcome} in {result.duration:.1f} s, "
        f"r_bar {result.metrics['r_bar']:.2f}"
    )
    fig.savefig(path, dpi=120)


def episode_from_config(cfg: DictConfig) -> EpisodeSpec:
    """The ``EpisodeSpec`` of an ``episode.yaml`` config."""
    obstacles = cfg.obstacles
    obstacles = (
        sample_obstacles(np.random.default_rng(cfg.seed))
        if obstacles is None
        else np.asarray(obstacles, dtype=float)
    )
    return EpisodeSpec(
        obstacles=obstacles, payload=cfg.payload, friction=cfg.friction, planner=cfg.planner,
        policy=cfg.policy, filter=cfg.filter.name, timeout=cfg.timeout, pose_noise=tuple(cfg.pose_noise),
        walls=cfg.walls, seed=cfg.seed, objective=cfg.filter.objective, delta=cfg.filter.delta,
    )  # fmt: skip


def load_model(cfg: DictConfig, spec: EpisodeSpec) -> ValueFunction | None:
    """The exported model at ``cfg.onnx`` when the filter reads it, else None."""
    return ValueFunction.load(cfg.onnx) if filter_kind(spec.filter).needs_model else None


def episode(cfg: DictConfig) -> EpisodeResult:
    """Runs the configured episode and writes its figure (and, on request, its video and its MCAP
    log) under ``cfg.output_dir``."""
    spec = episode_from_config(cfg)
    if cfg.video.enabled and cfg.video.camera not in ("arena", "follow"):
        raise ValueError(f"video.camera must be 'arena' or 'follow', got {cfg.video.camera!r}")
    value_function = load_model(cfg, spec)
    result = run_episode(spec, value_function)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot_episode(spec, result, out / "episode.png")
    log.info(
        "%s/%s + %s: %s after %.1f s; v_bar %.2f m/s, r_bar %.2f, q_bar %.2f m; figure %s",
        spec.planner, spec.policy, spec.filter, result.outcome, result.duration, result.metrics["v_bar"],
        result.metrics["r_bar"], result.metrics["q_bar"], out / "episode.png",
    )  # fmt: skip
    lidar = DeploymentSpec().lidar if value_function is None else value_function.spec.lidar
    if cfg.video.enabled:
        from sim.video import write_video  # matplotlib and the renderer only when asked

        path = write_video(spec, result, out / "episode.mp4", camera=cfg.video.camera, lidar=lidar)
        log.info("video %s", path)
    if cfg.log:
        from sim.recording import write_log

        log.info("log %s (open it in Foxglove)", write_log(spec, result, out / "episode.mcap", lidar=lidar))
    return result


@hydra.main(version_base="1.3", config_path="../conf", config_name="episode")
def main(cfg: DictConfig) -> None:
    episode(cfg)


if __name__ == "__main__":
    main()
