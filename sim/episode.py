"""One benchmark episode in MuJoCo (paper section VI-D; SPEC section 10), and ``python -m sim.episode``.

The loop, at the control period: the pose estimate (truth plus optional noise); a scan every scan
period; the nominal planner's twist; the filter's twist from x_r (the pose relative to where the
scan was taken), the scan and the estimated disturbance bound; the low-level tracker for one
control period of physics. The episode ends on a MuJoCo contact between the robot and an
obstacle (collision), within ``goal_radius`` of the goal (success), or at the timeout.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import hydra
import mujoco
import numpy as np

from data.failure import signed_distance
from data.geometry import LidarSpec, to_origin_frame
from data.settings import GridSpec, SolverSpec
from ocr_vn.spec import ControlBox
from sim.filters import FILTERS, BarrierFilter, NoFilter, Observation, OCRFilter, OracleFilter
from sim.lidar import MujocoLidar
from sim.planners import PLANNERS, CollisionSeeker, NaiveGoalSeeker, PredictiveSampling
from sim.robot import Tracker
from sim.scene import Scene, SceneSpec, sample_obstacles

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the scene's condition, the controller and the filter.

    Attributes:
        obstacles: (n, 3) circles (cx, cy, r) m.
        payload: kg; friction: mu (paper Table V).
        planner: one of ``sim.planners.PLANNERS``; policy: a ``sim.robot.TRACKERS`` name.
        filter: one of ``sim.filters.FILTERS``.
        start: (3,) pose; goal: (2,) m; goal_radius: m; timeout: s.
        control_period, scan_period, sim_dt: s.
        pose_noise: standard deviation of the pose estimate's error (m, m, rad).
        oracle_bound: the disturbance bound the oracle's exact grid is solved for.
        walls: half-size (m) of a walled square arena, or None.
        seed: for the planner's sampling and the pose noise.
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

    def __post_init__(self) -> None:
        for name, value, allowed in (("planner", self.planner, PLANNERS), ("filter", self.filter, FILTERS)):
            if value not in allowed:
                raise ValueError(f"{name} {value!r} not found; available: {allowed}")
        if self.scan_period < self.control_period:
            raise ValueError(
                f"scan_period {self.scan_period} s must be at least control_period {self.control_period} s"
            )


@dataclass
class EpisodeResult:
    """What happened, step by step (T control steps) and in summary.

    ``records`` holds the OCR filter's ``FilterRecord`` of every step (value, delta, bound, slack).
    """

    outcome: str
    duration: float
    poses: np.ndarray
    nominal: np.ndarray
    applied: np.ndarray
    active: np.ndarray
    clearance: np.ndarray
    records: list = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def bounds(self) -> np.ndarray | None:
        """(T, 2) the disturbance bounds the OCR filter used (None for other filters)."""
        return np.array([r.bound for r in self.records]) if self.records else None


def make_filter(
    spec: EpisodeSpec, value_function, box: ControlBox, lidar: LidarSpec, oracle_cache: dict | None = None
):
    """The episode's filter object (see ``sim.filters``).

    ``oracle_cache`` keeps oracle filters by scene, so the exact grid of a scene is solved once.
    """
    if spec.filter == "none":
        return NoFilter()
    if spec.filter == "cbf":
        return BarrierFilter(lidar.bearings(), spec.robot_radius, box.lo, box.hi)
    if spec.filter == "oracle":
        grid = GridSpec(lo=(-7.0, -7.0, -math.pi), hi=(7.0, 7.0, math.pi), shape=(71, 71, 36))
        return OracleFilter(
            spec.obstacles, spec.robot_radius, np.array(spec.oracle_bound), grid, box, SolverSpec()
        )
    if value_function is None:
        raise ValueError(f"filter {spec.filter!r} needs the exported model (ValueFunction)")
    return OCRFilter(value_function, spec.filter, spec.control_period)


def run_episode(spec: EpisodeSpec, value_function=None, oracle_cache: dict | None = None) -> EpisodeResult:
    """Runs one episode; deterministic for a given spec."""
    scene = Scene.build(
        SceneSpec(
            spec.obstacles,
            spec.robot_radius,
            spec.payload,
            spec.friction,
            spec.start,
            spec.sim_dt,
            spec.walls,
        )
    )
    lidar_spec = LidarSpec() if value_function is None else value_function.spec.lidar
    box = ControlBox() if value_function is None else value_function.spec.control
    lidar = MujocoLidar(scene, lidar_spec)
    tracker = Tracker(scene, spec.policy, spec.control_period)
    goal = np.asarray(spec.goal, dtype=float)
    planner = {
        "NVE": lambda: NaiveGoalSeeker(goal, box),
        "HMN": lambda: CollisionSeeker(spec.obstacles, box),
        "PS": lambda: PredictiveSampling(goal, box, lidar_spec, spec.robot_radius, seed=spec.seed),
    }[spec.planner]()
    safety = make_filter(spec, value_function, box, lidar_spec, oracle_cache)
    rng = np.random.default_rng([spec.seed, 7])
    scan_every = max(1, round(spec.scan_period / spec.control_period))
    poses, nominals, applied, active, clearance = [], [], [], [], []
    outcome, previous = "timeout", None
    steps = int(round(spec.timeout / spec.control_period))
    for step in range(steps):
        true_pose = scene.pose
        pose = true_pose + rng.normal(0.0, 1.0, 3) * np.asarray(spec.pose_noise)
        if step % scan_every == 0:
            scan, scan_pose, scan_step = lidar.scan(), pose, step
        nominal = planner(pose, scan)
        observation = Observation(
            to_origin_frame(pose, scan_pose),
            scan,
            (step - scan_step) * spec.control_period,
            pose,
            true_pose,
            previous,
        )
        twist, intervened = safety(nominal, observation)
        tracker.step(twist)
        previous = twist
        poses.append(true_pose)
        nominals.append(nominal)
        applied.append(twist)
        active.append(intervened)
        clearance.append(float(signed_distance(scene.pose[:2], spec.obstacles, spec.robot_radius)))
        if scene.in_collision():
            outcome = "collision"
            break
        if np.hypot(*(scene.pose[:2] - goal)) < spec.goal_radius:
            outcome = "success"
            break
    result = EpisodeResult(
        outcome=outcome,
        duration=len(poses) * spec.control_period,
        poses=np.array(poses),
        nominal=np.array(nominals),
        applied=np.array(applied),
        active=np.array(active),
        clearance=np.array(clearance),
        records=safety.records if isinstance(safety, OCRFilter) else [],
    )
    result.metrics = episode_metrics(result, spec.control_period)
    return result


def episode_metrics(result: EpisodeResult, control_period: float) -> dict[str, float]:
    """v_bar (mean speed, m/s), r_bar (filter activation rate) and q_bar (mean clearance, m)."""
    path = np.hypot(*np.diff(result.poses[:, :2], axis=0).T).sum() if len(result.poses) > 1 else 0.0
    return {
        "v_bar": float(path / max(result.duration, control_period)),
        "r_bar": float(np.mean(result.active)) if len(result.active) else 0.0,
        "q_bar": float(np.mean(result.clearance)) if len(result.clearance) else 0.0,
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


def write_video(spec: EpisodeSpec, result: EpisodeResult, path: Path, fps: int = 25) -> bool:
    """An MP4 of the episode replayed through ``mujoco.Renderer``; False (with a log line) without OpenGL."""
    try:
        import imageio.v3 as iio

        scene = Scene.build(
            SceneSpec(spec.obstacles, spec.robot_radius, spec.payload, spec.friction, spec.start)
        )
        renderer = mujoco.Renderer(scene.model, 360, 640)
    except Exception as err:  # no GL context (headless without EGL/OSMesa) or no imageio
        log.warning("no video: %s (set MUJOCO_GL=egl or osmesa where available)", err)
        return False
    every = max(1, round(1 / (fps * spec.control_period)))
    frames = []
    for pose in result.poses[::every]:
        scene.data.qpos[:3] = pose
        mujoco.mj_forward(scene.model, scene.data)
        renderer.update_scene(scene.data)
        frames.append(renderer.render())
    iio.imwrite(path, np.stack(frames), fps=fps)
    return True


def episode_from_config(cfg) -> EpisodeSpec:
    """The ``EpisodeSpec`` of an ``episode.yaml`` config."""
    obstacles = cfg.obstacles
    obstacles = (
        sample_obstacles(np.random.default_rng(cfg.seed))
        if obstacles is None
        else np.asarray(obstacles, dtype=float)
    )
    return EpisodeSpec(
        obstacles=obstacles, payload=cfg.payload, friction=cfg.friction, planner=cfg.planner,
        policy=cfg.policy, filter=cfg.filter, timeout=cfg.timeout, pose_noise=tuple(cfg.pose_noise),
        walls=cfg.walls, seed=cfg.seed,
    )  # fmt: skip


@hydra.main(version_base="1.3", config_path="../conf", config_name="episode")
def main(cfg) -> None:
    spec = episode_from_config(cfg)
    value_function = None
    if spec.filter.startswith("ocr"):
        from ocr_vn.runtime import ValueFunction

        value_function = ValueFunction.load(cfg.model)
    result = run_episode(spec, value_function)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot_episode(spec, result, out / "episode.png")
    log.info(
        "%s/%s + %s: %s after %.1f s; v_bar %.2f m/s, r_bar %.2f, q_bar %.2f m; figure %s",
        spec.planner, spec.policy, spec.filter, result.outcome, result.duration, result.metrics["v_bar"],
        result.metrics["r_bar"], result.metrics["q_bar"], out / "episode.png",
    )  # fmt: skip
    if cfg.video and write_video(spec, result, out / "episode.mp4"):
        log.info("video %s", out / "episode.mp4")


if __name__ == "__main__":
    main()
