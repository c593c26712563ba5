"""MuJoCo scenes from an environment description (SPEC section 10).

The robot is a disc of the robot radius on planar joints (x, y, yaw); obstacles are static
cylinders at exact positions (the MJCF is written with full float precision: six decimals already
give 1e-4 m LiDAR errors on grazing rays). The robot collides only with obstacles: the floor is
drawn, and its friction enters the low-level tracker's traction limit (``sim.robot``) rather
than a contact model.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ocr_vn.utils import wrap_angle

GO1_MASS = 12.0  # kg, a Go1-like body
HEIGHT = 0.3  # m, the robot's and the obstacles' cylinder height
OBSTACLE_GROUP, ROBOT_GROUP = 1, 2


@dataclass(frozen=True)
class SceneSpec:
    """One scene.

    Attributes:
        obstacles: (n, 3) circles (cx, cy, r) in m.
        robot_radius: m.
        payload: kg added to the robot's mass (may be negative, as in the paper's Table V).
        friction: the floor's friction coefficient mu.
        start: (3,) initial pose (m, m, rad).
        timestep: physics step (s).
        walls: half-size (m) of a square arena closed by walls, or None for an open floor.
    """

    obstacles: np.ndarray
    robot_radius: float = 0.3
    payload: float = 0.0
    friction: float = 1.0
    start: tuple[float, float, float] = (-5.0, 0.0, 0.0)
    timestep: float = 0.002
    walls: float | None = None

    @property
    def mass(self) -> float:
        return GO1_MASS + self.payload


def scene_xml(spec: SceneSpec) -> str:
    """The MJCF of ``spec``; numbers written with repr() so that nothing is rounded."""
    if spec.mass <= 0:
        raise ValueError(f"robot mass {GO1_MASS} + payload {spec.payload} kg must be positive")
    if not spec.friction > 0:
        raise ValueError(f"friction must be positive, got {spec.friction}")
    r, h = float(spec.robot_radius), HEIGHT / 2
    obstacles = "\n".join(
        f'    <geom name="obstacle{i}" type="cylinder" pos="{cx!r} {cy!r} {h!r}" size="{rad!r} {h!r}" '
        f'group="{OBSTACLE_GROUP}" contype="2" conaffinity="1" rgba="0.55 0.55 0.6 1"/>'
        for i, (cx, cy, rad) in enumerate(np.asarray(spec.obstacles, dtype=float).reshape(-1, 3).tolist())
    )
    walls = ""
    if spec.walls is not None:
        a, t = float(spec.walls), 0.05  # inner half-size, wall half-thickness
        walls = "\n".join(
            f'    <geom name="wall{i}" type="box" pos="{px!r} {py!r} {h!r}" size="{sx!r} {sy!r} {h!r}" '
            f'group="{OBSTACLE_GROUP}" contype="2" conaffinity="1" rgba="0.6 0.5 0.4 1"/>'
            for i, (px, py, sx, sy) in enumerate(
                [
                    (a + t, 0.0, t, a + 2 * t),
                    (-a - t, 0.0, t, a + 2 * t),
                    (0.0, a + t, a, t),
                    (0.0, -a - t, a, t),
                ]
            )
        )
    x, y, yaw = (float(v) for v in spec.start)
    return f"""<mujoco model="ocr_scene">
  <option timestep="{spec.timestep!r}" gravity="0 0 0" integrator="implicitfast"/>
  <worldbody>
    <light pos="0 0 8" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="12 12 0.1" friction="{float(spec.friction)!r} 0.005 0.0001"
          contype="0" conaffinity="0" rgba="0.85 0.85 0.8 1"/>
{obstacles}
{walls}
    <body name="robot" pos="0 0 {h!r}">
      <joint name="x" type="slide" axis="1 0 0" ref="0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="robot" type="cylinder" size="{r!r} {h!r}" mass="{spec.mass!r}" group="{ROBOT_GROUP}"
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
class Scene:
    """A compiled scene with its ids, reset to the start pose."""

    spec: SceneSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    robot_body: int
    robot_geom: int
    obstacle_geoms: np.ndarray

    @classmethod
    def build(cls, spec: SceneSpec) -> Scene:
        model = mujoco.MjModel.from_xml_string(scene_xml(spec))
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_forward(model, data)
        names = [f"obstacle{i}" for i in range(len(spec.obstacles))]
        if spec.walls is not None:
            names += [f"wall{i}" for i in range(4)]
        obstacles = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names], dtype=np.int64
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
        x, y, yaw = self.data.qpos[:3]
        return np.array([x, y, wrap_angle(yaw)])

    @property
    def velocity(self) -> np.ndarray:
        """(3,) world-frame (vx, vy, yaw rate)."""
        return self.data.qvel[:3].copy()

    @property
    def lidar_height(self) -> float:
        """z (m) of the LiDAR's ray origins: the disc's mid-height."""
        return HEIGHT / 2

    def fallen(self) -> bool:
        """A disc on planar joints cannot fall (the legged scene of ``sim.go1`` can)."""
        return False

    def in_collision(self) -> bool:
        """Whether MuJoCo reports a contact between the robot and an obstacle (call after mj_forward)."""
        contacts = self.data.contact[: self.data.ncon]
        return any(
            (c.geom1 == self.robot_geom and c.geom2 in self.obstacle_geoms)
            or (c.geom2 == self.robot_geom and c.geom1 in self.obstacle_geoms)
            for c in contacts
        )


def sample_obstacles(
    rng: np.random.Generator,
    count: int = 4,
    center_range: float = 2.0,
    radius_range: tuple[float, float] = (0.1, 1.0),
    min_gap: float = 0.8,
    max_tries: int = 1000,
) -> np.ndarray:
    """(count, 3) circles with centres uniform in [-c, c]^2 and radii uniform (SPEC section 10).

    Any two circles keep ``min_gap`` m between their surfaces (by rejection), so that a robot of
    0.3 m radius can pass between them and a path to the goal exists.
    """
    circles: list[np.ndarray] = []
    for _ in range(max_tries):
        candidate = np.array([*rng.uniform(-center_range, center_range, 2), rng.uniform(*radius_range)])
        if all(np.hypot(*(candidate[:2] - c[:2])) - candidate[2] - c[2] >= min_gap for c in circles):
            circles.append(candidate)
            if len(circles) == count:
                return np.array(circles)
    raise ValueError(
        f"could not place {count} obstacles {min_gap} m apart in [-{center_range}, {center_range}]^2"
    )
