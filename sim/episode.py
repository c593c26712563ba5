"""One episode in MuJoCo (paper section VI-D; docs/benchmark.md): the one step function and its metrics.

``Episode.step`` is the one control step that every caller shares (the benchmark's episodes
through ``run_episode``, teleoperation, replays and the ``bench/`` scripts): the pose estimate
(truth plus optional noise); a scan every scan period; the nominal twist (the planner's, or the
one given, as the keyboard's); the filter's twist from x_r (the pose relative to where the scan
was taken), the scan, its age and the estimated disturbance bound; the low-level controller for
one control period of physics. An episode ends on a MuJoCo contact between the robot and an
obstacle (collision), a legged robot's fall, within ``goal_radius`` of the goal (success), or at
the timeout. A scene's movers (``sim.movers``) take their places at the start of every step, before
the scan; a collision records how fast the robot itself was going (``contact_speed``), since a
person who walks into a robot that stands still is no failure of its filter. A push
(``EpisodeSpec.pushes``) is a force on the robot's body (the disc, the Go1's trunk) across its
heading, its impulse spread over ``PUSH_DURATION``, applied from the step at its time on.

The planner, the low-level policy (which brings its own scene) and the filter come from the
registries ``sim.planners.PLANNERS``, ``sim.robots.POLICIES`` and ``sim.filters.FILTERS``; the
LiDAR and the control box are the loaded model's (``ValueFunction.spec``), or the contract's
defaults without a model.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from data.failure import signed_distance
from data.geometry import to_origin_frame
from ocr_vn.runtime import StallDetector, ValueFunction
from ocr_vn.spec import DeploymentSpec
from sim.arena import box_clearance
from sim.filters import FilterContext, filter_kind
from sim.filters.grids import OracleGrids
from sim.lidar import MujocoLidar
from sim.movers import SceneMovers, mover_clearance
from sim.planners import planner_kind
from sim.robots import policy_kind
from sim.types import Decision, EpisodeResult, EpisodeSpec, Observation, Step

PUSH_DURATION = 0.1  # s, how long a push's force lasts


def scan_interval(spec: EpisodeSpec) -> int:
    """Control steps between two scans: a scan is taken at the steps k with k % interval == 0."""
    return max(1, round(spec.scan_period / spec.control_period))


def scan_steps(spec: EpisodeSpec, steps: int) -> np.ndarray:
    """(T,) int, for each of the ``steps`` control steps the step at which its latest scan was taken."""
    k = np.arange(steps)
    return k - k % scan_interval(spec)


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
        low_level, planner = policy_kind(spec.policy), planner_kind(spec.planner)
        safety = filter_kind(spec.filter)
        box = deployment.control if low_level.box is None else low_level.box
        if not deployment.control.contains(box):
            raise ValueError(
                f"policy {spec.policy!r} tracks the box v {box.v}, w {box.w}, which the model's box "
                f"v {deployment.control.v}, w {deployment.control.w} does not contain"
            )
        # the planner, the filters' QP and the oracle's grid use the twists the robot really tracks
        self.deployment = replace(deployment, control=box)
        self.scene = low_level.build_scene(low_level.arena(spec))
        self.movers = (
            SceneMovers(self.scene.model, self.scene.data, spec.movers, spec.robot_radius)
            if spec.movers
            else None
        )
        self._mover_states: np.ndarray | None = None
        self.articulated = low_level.articulated  # record qpos at each step (EpisodeResult.qpos)
        self.controller = low_level.make_controller(self.scene, spec.control_period)
        self.lidar = MujocoLidar(self.scene, self.deployment.lidar)
        self.planner = planner.build(spec, self.deployment)
        grids = OracleGrids() if grids is None else grids
        lead = low_level.lead if spec.filter_settings.lead is None else spec.filter_settings.lead
        context = FilterContext(spec, self.deployment, value_function, grids, lambda: self._true_pose, lead)
        self.filter = safety.build(context)
        self.goal = np.asarray(spec.goal, dtype=float)
        self._goal = self.goal.tolist()
        self.index = 0
        self._rng = np.random.default_rng([spec.seed, 7])
        self._noisy = any(sigma != 0 for sigma in spec.pose_noise)
        self._scan_every = scan_interval(spec)
        self._previous: np.ndarray | None = None
        self._true_pose = self.scene.pose  # read again by each observe: a viewer may move the robot
        obstacles = np.asarray(spec.obstacles, dtype=np.float64).reshape(-1, 3)
        self._obstacles = obstacles if len(obstacles) else None  # converted once, not every step
        self._boxes = np.array(self.scene.spec.wall_boxes()).reshape(-1, 4)
        # each push as the control steps it spans and its force (N, to the left of the heading)
        steps = max(1, round(PUSH_DURATION / spec.control_period))
        self._pushes = [
            (round(t / spec.control_period), steps, impulse / (steps * spec.control_period))
            for t, impulse in spec.pushes
        ]

    def clearance(self, positions: np.ndarray, movers: np.ndarray | None = None) -> np.ndarray:
        """(T,) m, the robot disc's distance to the nearest obstacle at positions (T, 2) (+inf in
        an empty arena), movers at their states (T, m, 3) included; one call for a whole episode's
        steps."""
        nearest = np.full(len(positions), np.inf)
        if self._obstacles is not None:
            nearest = signed_distance(positions, self._obstacles, self.spec.robot_radius)
        if len(self._boxes):
            nearest = np.minimum(nearest, box_clearance(positions, self._boxes) - self.spec.robot_radius)
        if movers is not None:
            nearest = np.minimum(
                nearest, mover_clearance(positions, movers, self.spec.movers, self.spec.robot_radius)
            )
        return nearest

    @property
    def max_steps(self) -> int:
        """Control steps until the timeout."""
        return int(round(self.spec.timeout / self.spec.control_period))

    def step(self, nominal: np.ndarray | None = None) -> Step:
        """Advances one control period: ``observe``, the filter, the low-level controller, ``conclude``.

        Args:
            nominal: (2,) the nominal twist (v m/s, w rad/s); None asks the episode's planner.

        Returns:
            The step, with ``outcome`` "collision", "fall" or "success" when it ends the episode
            (None otherwise; the caller decides what a timeout is).
        """
        observed = self.observe(nominal)
        (decision,) = decide([self], [observed])
        follow([self], [decision])
        return self.conclude(*observed, decision)

    def observe(self, nominal: np.ndarray | None = None) -> tuple[np.ndarray, Observation]:
        """The first part of a step: the pose estimate, the scan when one is due and the nominal
        twist (the planner's unless given), as the filter will see them: (nominal (2,), observation)."""
        spec = self.spec
        self._true_pose = self.scene.pose
        self._true_qpos = self.scene.data.qpos.copy() if self.articulated else None
        if self.movers is not None:
            self._mover_states = self.movers.place(self.index * spec.control_period, self._true_pose)
        if self._pushes:
            self._push()
        estimate = self.controller.pose_estimate
        pose = self._true_pose.copy() if estimate is None else estimate
        if self._noisy:  # the noise's draws are the estimate's alone, so a noiseless one skips them
            pose += self._rng.normal(0.0, 1.0, 3) * np.asarray(spec.pose_noise)
        if self.index % self._scan_every == 0:
            self._scan, self._scan_pose, self._scan_index = self.lidar.scan(self._true_pose), pose, self.index
        if nominal is None:
            nominal = self.planner(pose, self._scan, self._scan_pose)
        age = (self.index - self._scan_index) * spec.control_period
        relative = to_origin_frame(pose, self._scan_pose)
        return np.asarray(nominal, dtype=float), Observation(relative, self._scan, age, pose, self._previous)

    def _push(self) -> None:
        """Sets the robot body's external force for this control step: the pushes under way, each
        across the true heading."""
        force = sum(f for start, steps, f in self._pushes if start <= self.index < start + steps)
        yaw = float(self._true_pose[2])
        applied = self.scene.data.xfrc_applied[self.scene.robot_body]
        applied[:2] = force * np.array([-math.sin(yaw), math.cos(yaw)])

    def conclude(self, nominal: np.ndarray, observation: Observation, decision: Decision) -> Step:
        """The last part of a step, after the controller followed ``decision``'s twist: the outcome."""
        scene, twist = self.scene, decision.twist
        self._previous, self.index = twist, self.index + 1
        position = scene.pose[:2]
        x, y = position.tolist()
        outcome = None
        if scene.in_collision():
            outcome = "collision"
        elif scene.fallen():
            outcome = "fall"
        elif math.hypot(x - self._goal[0], y - self._goal[1]) < self.spec.goal_radius:
            outcome = "success"
        return Step(
            pose=self._true_pose,
            nominal=nominal,
            applied=np.asarray(twist, dtype=float),
            active=bool(decision.active),
            position=position,
            velocity=scene.velocity,
            scan=observation.scan,
            scan_pose=self._scan_pose,
            scan_age=observation.scan_age,
            record=decision.record,
            outcome=outcome,
            qpos=self._true_qpos,
            movers=self._mover_states,
        )


def batches(items: Sequence, method: str) -> dict[type, list[int]]:
    """Indices of ``items`` by class, each class checked to implement its batch ``method`` where it
    implements the lone call (``__call__`` for ``decide_many``, ``step`` for ``step_many``): a
    subclass that overrides only the lone call would otherwise run through its parent's batch."""
    groups: dict[type, list[int]] = {}
    for i, item in enumerate(items):
        groups.setdefault(type(item), []).append(i)
    for cls in groups:
        _check_batch(cls, method)
    return groups


@functools.cache
def _check_batch(cls: type, method: str) -> None:
    """``batches``' check of one class, made once per class (every control step asks again)."""
    lone = {"decide_many": "__call__", "step_many": "step"}[method]
    owners = [next((c for c in cls.__mro__ if name in vars(c)), None) for name in (lone, method)]
    if owners[1] is None:
        raise TypeError(f"{cls.__name__} has no {method}: sim.types declares it beside {lone}")
    if owners[0] is not owners[1] and issubclass(owners[0], owners[1]):
        raise TypeError(
            f"{cls.__name__} overrides {lone} in {owners[0].__name__} but inherits {method} from "
            f"{owners[1].__name__}: define {method} beside it (sim.types)"
        )


def decide(episodes: Sequence[Episode], observed: Sequence[tuple[np.ndarray, Observation]]) -> list[Decision]:
    """Every episode's filter decision for its (nominal, observation), one ``decide_many`` per
    filter class: the one path of a lone episode (``Episode.step``) and of the lockstep engine."""
    filters = [e.filter for e in episodes]
    decisions: list[Decision | None] = [None] * len(episodes)
    for cls, members in batches(filters, "decide_many").items():
        answers = cls.decide_many(
            [filters[i] for i in members],
            [observed[i][0] for i in members],
            [observed[i][1] for i in members],
        )
        for i, answer in zip(members, answers, strict=True):
            decisions[i] = Decision(*answer)  # any (twist, active, record) triple
    return decisions


def follow(episodes: Sequence[Episode], decisions: Sequence[Decision]) -> None:
    """Every episode's low-level controller follows its decision's twist, one ``step_many`` per
    controller class (as ``decide``)."""
    controllers = [e.controller for e in episodes]
    for cls, members in batches(controllers, "step_many").items():
        cls.step_many([controllers[i] for i in members], np.array([decisions[i].twist for i in members]))


def run_episode(
    spec: EpisodeSpec, value_function: ValueFunction | None = None, grids: OracleGrids | None = None
) -> EpisodeResult:
    """Runs one episode to its end; deterministic for a given spec (see ``Episode`` for the args)."""
    episode = Episode(spec, value_function, grids)
    steps = []
    for _ in range(episode.max_steps):
        steps.append(episode.step())
        if steps[-1].outcome is not None:
            break
    return episode_result(episode, steps)


def planar_speed(velocities: np.ndarray) -> np.ndarray:
    """(T,) m/s, the planar speed of world-frame velocities (T, 3)."""
    return np.hypot(velocities[:, 0], velocities[:, 1])


def episode_result(episode: Episode, steps: list[Step]) -> EpisodeResult:
    """The result of ``episode`` from its steps (the last one's outcome, or a timeout)."""
    outcome = steps[-1].outcome if steps and steps[-1].outcome is not None else "timeout"
    movers = np.array([s.movers for s in steps]).reshape(len(steps), -1, 3) if episode.movers else None
    result = EpisodeResult(
        outcome=outcome,
        duration=len(steps) * episode.spec.control_period,
        **{
            name: np.array([getattr(s, key) for s in steps]).reshape(len(steps), *shape)
            for name, key, shape in (
                ("poses", "pose", (3,)),
                ("nominal", "nominal", (2,)),
                ("applied", "applied", (2,)),
                ("active", "active", ()),
                ("scans", "scan", (episode.deployment.lidar.num_rays,)),
                ("scan_poses", "scan_pose", (3,)),
            )
        },
        clearance=episode.clearance(np.array([s.position for s in steps]).reshape(len(steps), 2), movers),
        speed=planar_speed(np.array([s.velocity for s in steps]).reshape(len(steps), 3)),
        records=[s.record for s in steps if s.record is not None],
        delta=episode.filter.delta,
        qpos=(
            np.array([s.qpos for s in steps]).reshape(len(steps), episode.scene.model.nq)
            if episode.articulated
            else None
        ),
        movers=movers,
    )
    result.metrics = episode_metrics(result, episode.spec.control_period)
    return result


def episode_metrics(result: EpisodeResult, control_period: float) -> dict[str, float]:
    """One trial's numbers (paper VI-C, and what HMN and the deadlock analysis need).

    Returns:
        v_bar: m/s, path length over duration. r_bar: the filter's activation rate.
        q_bar: m, the trial's minimum clearance to the obstacle set (the benchmark averages it
            over successful trials). stall: the fraction of steps slower than the stall detector's
            speed while the nominal asks for more than its nominal speed (``StallDetector``).
            first_intervention: s, the time of the first active step (NaN: none). deviation: mean
            ||u - u_nom|| over the active steps, in the QP's own (m/s, rad/s) metric (NaN: none).
            clipped: the fraction of steps whose disturbance bound was clipped to the trained range
            (NaN: no records). overspeed: the fraction of the active steps whose forward speed
            exceeds the nominal's by more than 1 mm/s; excess_speed: m/s, the most it exceeded
            the nominal's at an active step, 0 if never (both NaN: none active). contact_speed:
            m/s, the robot's planar speed at the start of the step that ended in a collision (the
            previous step's speed; 0 at the first step; NaN: no collision).
    """
    steps = len(result.active)
    path = np.hypot(*np.diff(result.poses[:, :2], axis=0).T).sum() if steps > 1 else 0.0
    active = np.asarray(result.active, dtype=bool)
    nan, stall = float("nan"), StallDetector()
    excess = result.applied[:, 0] - result.nominal[:, 0] if steps else np.zeros(0)
    stalled = (result.speed < stall.speed) & (result.nominal[:, 0] > stall.nominal_speed) if steps else active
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
        "overspeed": float(np.mean(excess[active] > 1e-3)) if active.any() else nan,
        "excess_speed": float(max(excess[active].max(), 0.0)) if active.any() else nan,
        "contact_speed": (
            (float(result.speed[-2]) if steps > 1 else 0.0) if result.outcome == "collision" else nan
        ),
    }
