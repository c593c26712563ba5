"""The disc robot (docs/benchmark.md): a cylinder on planar joints and its low-level trackers.

The robot is a disc of the robot radius on planar joints (x, y, yaw); obstacles are static
cylinders at exact positions (the MJCF is written with full float precision: six decimals already
give 1e-4 m LiDAR errors on grazing rays). The robot collides only with obstacles: the floor is
drawn, and its friction enters the tracker's traction limit rather than a contact model; a floor
patch of its own friction (a slippery tarp) is drawn on the floor and sets that limit while the
disc's centre is on it. The disc has no rough floor: it has no legs to walk bumps with.

The trackers push the robot's planar velocity towards the commanded one (v along the heading,
no sideways velocity) with a force tuned for the nominal mass ``DISC_MASS``, limited by traction,
|F| <= mu m g, and by what the legs can deliver, |F| <= 1.2 m_nominal g; the yaw rate likewise
with a torque limited by those forces times the radius. Low friction therefore makes the robot
slide on when it brakes and drift outwards when it turns; a payload makes it respond and stop more
slowly, since the gains and the leg limit do not know about it. This is the unmodelled part of the
dynamics that the filter's disturbance estimate has to absorb.

Two characters, so that "one filter for any controller" is tried on more than one:
``agile`` (high gain, follows commands at once) and ``smooth`` (a first-order lag on the command
before a gentler gain, like a damped locomotion policy).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numba
import numpy as np

from ocr_vn.utils import wrap_angle
from sim import native
from sim.arena import DISC_HEIGHT, OBSTACLE_GROUP, ROBOT_GROUP, SceneSpec
from sim.movers import HIDDEN_Z

DISC_MASS = 12.0  # kg, the disc robot's nominal mass (about a Go1's)
LIDAR_HEIGHT = DISC_HEIGHT / 2  # m, the disc's LiDAR sits at its mid-height
MOVER_RGBA = "0.85 0.45 0.2 1"  # the movers in orange, apart from the grey standing obstacles
PATCH_RGBA = "0.45 0.7 0.95 1"  # a floor patch of its own friction in light blue, as the figures draw it


def disc_mass(spec: SceneSpec) -> float:
    """kg, the disc's mass with the spec's payload."""
    return DISC_MASS + spec.payload


def scene_xml(spec: SceneSpec) -> str:
    """The MJCF of ``spec``; numbers written with repr() so that nothing is rounded."""
    mass = disc_mass(spec)
    if mass <= 0:
        raise ValueError(f"robot mass {DISC_MASS} + payload {spec.payload} kg must be positive")
    if not spec.friction > 0:
        raise ValueError(f"friction must be positive, got {spec.friction}")
    if spec.bumps > 0:
        raise ValueError(f"the disc rolls on a flat floor; bumps {spec.bumps} m need a legged robot (go1)")
    r, h, o = float(spec.robot_radius), DISC_HEIGHT / 2, float(spec.obstacle_height) / 2
    patches = "\n".join(
        f'    <geom name="patch{i}" type="box" pos="{cx!r} {cy!r} 0.0005" size="{hx!r} {hy!r} 0.0005" '
        f'contype="0" conaffinity="0" rgba="{PATCH_RGBA}"/>'
        for i, (cx, cy, hx, hy, _) in enumerate(spec.patches)
    )
    obstacles = "\n".join(
        f'    <geom name="obstacle{i}" type="cylinder" pos="{cx!r} {cy!r} {o!r}" size="{rad!r} {o!r}" '
        f'group="{OBSTACLE_GROUP}" contype="2" conaffinity="1" rgba="0.55 0.55 0.6 1"/>'
        for i, (cx, cy, rad) in enumerate(spec.circles)
    )
    walls = "\n".join(
        f'    <geom name="wall{i}" type="box" pos="{px!r} {py!r} {o!r}" size="{sx!r} {sy!r} {o!r}" '
        f'group="{OBSTACLE_GROUP}" contype="2" conaffinity="1" rgba="0.6 0.5 0.4 1"/>'
        for i, (px, py, sx, sy) in enumerate(spec.wall_boxes())
    )
    movers = "\n".join(
        f'    <body name="{name}" mocap="true" pos="0 0 {HIDDEN_Z!r}"><geom name="{name}" type="{kind}" '
        f'pos="0 0 {o!r}" size="{" ".join(repr(float(v)) for v in size)}" group="{OBSTACLE_GROUP}" '
        f'contype="2" conaffinity="1" rgba="{MOVER_RGBA}"/></body>'
        for name, kind, size in spec.mover_geoms(float(spec.obstacle_height))
    )
    x, y, yaw = (float(v) for v in spec.start)
    return f"""<mujoco model="ocr_scene">
  <option timestep="{spec.timestep!r}" gravity="0 0 0" integrator="implicitfast"/>
  <worldbody>
    <light pos="0 0 8" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="12 12 0.1" friction="{float(spec.friction)!r} 0.005 0.0001"
          contype="0" conaffinity="0" rgba="0.85 0.85 0.8 1"/>
{patches}
{obstacles}
{walls}
{movers}
    <body name="robot" pos="0 0 {h!r}">
      <joint name="x" type="slide" axis="1 0 0" ref="0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="robot" type="cylinder" size="{r!r} {h!r}" mass="{mass!r}" group="{ROBOT_GROUP}"
            contype="1" conaffinity="2" rgba="0.2 0.4 0.8 1"/>
      <site name="heading" pos="{r!r} 0 {h!r}" size="0.04"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x"/>
    <motor name="fy" joint="y"/>
    <motor name="tau" joint="yaw"/>
  </actuator>
  <keyframe>
    <key name="start" qpos="{x!r} {y!r} {yaw!r}"/>
  </keyframe>
</mujoco>
"""


@dataclass
class DiscScene:
    """A compiled disc scene with its ids, reset to the start pose (a ``sim.types.Scene``)."""

    spec: SceneSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    robot_body: int
    robot_geom: int
    obstacle_geoms: np.ndarray

    @classmethod
    def build(cls, spec: SceneSpec) -> DiscScene:
        model = mujoco.MjModel.from_xml_string(scene_xml(spec))
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_forward(model, data)
        obstacles = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in spec.obstacle_names()],
            dtype=np.int64,
        )
        return cls(
            spec,
            model,
            data,
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot"),
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "robot"),
            obstacles,
        )

    @property
    def pose(self) -> np.ndarray:
        """(3,) the robot's true pose (x m, y m, yaw rad wrapped to [-pi, pi))."""
        x, y, yaw = self.data.qpos[:3].tolist()
        return np.array([x, y, wrap_angle(yaw)])

    @property
    def velocity(self) -> np.ndarray:
        """(3,) world-frame (vx, vy, yaw rate)."""
        return self.data.qvel[:3].copy()

    @property
    def lidar_height(self) -> float:
        """z (m) of the LiDAR's ray origins: the spec's (the disc's mid-height)."""
        return float(self.spec.lidar_height)

    def fallen(self) -> bool:
        """A disc on planar joints cannot fall (the legged scene of ``sim.robots.go1`` can)."""
        return False

    def in_collision(self) -> bool:
        """Whether MuJoCo reports a contact between the robot and an obstacle (call after mj_forward)."""
        if self.data.ncon == 0:  # the usual step: nothing touches
            return False
        robot, obstacles = self.robot_geom, set(self.obstacle_geoms.tolist())
        return any(
            (g1 == robot and g2 in obstacles) or (g2 == robot and g1 in obstacles)
            for g1, g2 in self.data.contact.geom.tolist()
        )


GRAVITY = 9.81
LEG_FORCE_LIMIT = 1.2 * DISC_MASS * GRAVITY  # N


def traction_limit(friction: float, spec: SceneSpec) -> float:
    """N, the most force the disc's tracker can push with on a floor of ``friction``: mu m g, and
    no more than its legs deliver."""
    return min(friction * disc_mass(spec) * GRAVITY, LEG_FORCE_LIMIT)


@dataclass(frozen=True)
class TrackerSpec:
    """A low-level policy.

    Attributes:
        gain: 1/s, how fast the velocity error is closed (before the traction limit).
        yaw_gain: 1/s, likewise for the yaw rate.
        lag: s, time constant of a first-order filter on the command (0: none).
    """

    gain: float
    yaw_gain: float
    lag: float = 0.0


TRACKERS = {
    "agile": TrackerSpec(gain=12.0, yaw_gain=12.0, lag=0.0),
    "smooth": TrackerSpec(gain=5.0, yaw_gain=5.0, lag=0.25),
}


class Tracker:
    """One tracker on a disc scene (a ``sim.types.LowLevelPolicy``): ``step(twist)`` per control period."""

    def __init__(self, scene: DiscScene, name: str, control_period: float):
        if name not in TRACKERS:
            raise ValueError(f"tracker {name!r} not found; available trackers: {sorted(TRACKERS)}")
        self.scene = scene
        self.spec = TRACKERS[name]
        self.control_period = control_period
        self.substeps = max(1, round(control_period / scene.model.opt.timestep))
        self._command = np.zeros(2)
        self._force_limit = traction_limit(scene.spec.friction, scene.spec)
        self._torque_limit = self._force_limit * scene.spec.robot_radius
        # each patch: its bounds (x0, x1, y0, y1) m and the force and torque limits on it
        self._patches = np.array(
            [
                (cx - hx, cx + hx, cy - hy, cy + hy, traction_limit(mu, scene.spec), 0.0)
                for cx, cy, hx, hy, mu in scene.spec.patches
            ]
        ).reshape(-1, 6)
        self._patches[:, 5] = self._patches[:, 4] * scene.spec.robot_radius
        # the gains are tuned for the nominal robot: a payload is not compensated
        self._mass = DISC_MASS
        self._inertia = DISC_MASS * scene.spec.robot_radius**2 / 2
        # views of the state and controls (MjData's buffers stay put): a third of an attribute's cost
        self._qpos, self._qvel, self._ctrl = scene.data.qpos, scene.data.qvel, scene.data.ctrl
        # for the compiled substeps of step_many: the buffers' addresses and the force law's constants
        if (scene.model.nq, scene.model.nv, scene.model.nu) != (3, 3, 3):
            raise ValueError(
                f"a disc scene has 3 planar joints and 3 motors, got nq, nv, nu "
                f"{scene.model.nq}, {scene.model.nv}, {scene.model.nu}"
            )
        self._native = native.addresses(scene.model, scene.data, "qpos", "qvel", "ctrl")
        self._law = (
            self._mass * self.spec.gain,
            self._inertia * self.spec.yaw_gain,
            self._force_limit,
            self._torque_limit,
        )

    pose_estimate = None  # the disc has no state estimator: the episode reads its true pose

    def step(self, twist: np.ndarray) -> None:
        """Follows ``twist`` (v m/s, w rad/s) for one control period: ``step_many`` of one."""
        self.step_many([self], np.asarray(twist, dtype=float)[None])

    @classmethod
    def step_many(cls, trackers: Sequence[Tracker], twists: np.ndarray) -> None:
        """Follows ``twists`` (R, 2) (v m/s, w rad/s) on the R trackers' scenes for one control period.

        The command filter runs here; the substeps of every robot then run in one compiled loop
        (``_follow``: the force law and MuJoCo's own C ``mj_step``), so a robot moves the same
        alone or in a batch.
        """
        twists = np.asarray(twists, dtype=float).reshape(len(trackers), 2)
        for tracker, twist in zip(trackers, twists, strict=True):
            if tracker.spec.lag > 0:
                alpha = tracker.control_period / (tracker.spec.lag + tracker.control_period)
                tracker._command = tracker._command + alpha * (twist - tracker._command)
            else:
                tracker._command = twist.copy()
        most = max(len(t._patches) for t in trackers)
        patches = np.full((len(trackers), most, 6), np.nan)  # NaN bounds: no patch there
        for k, tracker in enumerate(trackers):
            patches[k, : len(tracker._patches)] = tracker._patches
        _follow(
            np.array([t._native for t in trackers], dtype=np.intp),
            np.array([(*t._command, *t._law) for t in trackers]),
            patches,
            np.array([t.substeps for t in trackers], dtype=np.intp),
            native.STEP,
            native.FORWARD,
        )


@numba.njit(cache=True)
def _follow(
    robots: np.ndarray, laws: np.ndarray, patches: np.ndarray, substeps: np.ndarray, step: int, forward: int
) -> None:
    """``Tracker.step_many``'s physics: for robot k, ``robots[k]`` holds the addresses of its model,
    data, qpos, qvel and ctrl (``sim.native.addresses``), ``laws[k]`` its command (v, w), force and
    torque gains and limits, ``patches[k]`` (P, 6) its floor patches' bounds (x0, x1, y0, y1) and
    force and torque limits (NaN rows: none), ``substeps[k]`` its physics steps per control period."""
    for k in range(len(robots)):
        model, data = robots[k, 0], robots[k, 1]
        qpos, qvel, ctrl = (
            native.doubles(robots[k, 2], 3),
            native.doubles(robots[k, 3], 3),
            native.doubles(robots[k, 4], 3),
        )
        v, w, force_gain, torque_gain, floor_force, floor_torque = laws[k]
        for _ in range(substeps[k]):
            force_limit, torque_limit = floor_force, floor_torque
            for p in range(patches.shape[1]):  # the last patch under the centre sets the traction
                x0, x1, y0, y1 = patches[k, p, 0], patches[k, p, 1], patches[k, p, 2], patches[k, p, 3]
                if x0 <= qpos[0] <= x1 and y0 <= qpos[1] <= y1:
                    force_limit, torque_limit = patches[k, p, 4], patches[k, p, 5]
            yaw = qpos[2]
            fx, fy = force_gain * (v * np.cos(yaw) - qvel[0]), force_gain * (v * np.sin(yaw) - qvel[1])
            norm = np.hypot(fx, fy)
            if norm > force_limit:
                scale = force_limit / norm
                fx, fy = fx * scale, fy * scale
            ctrl[0], ctrl[1] = fx, fy
            ctrl[2] = min(max(torque_gain * (w - qvel[2]), -torque_limit), torque_limit)
            native.call(step, model, data)
        # contacts after mj_step describe the state before integration; refresh them
        native.call(forward, model, data)
