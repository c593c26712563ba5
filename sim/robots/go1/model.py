"""A Unitree Go1 in the MuJoCo scene: the legged counterpart of ``sim.robots.disc.DiscScene``.

The robot is Google DeepMind's MuJoCo Playground Go1 (``go1_mjx_fullcollisions.xml`` from the
``playground`` wheel, Apache-2.0), with its real kinematics, masses, inertias, joint ranges, joint
damping and friction, and primitive collision geoms on every link. The wheel does not carry the
visual meshes it points to, so the file is loaded through ``mujoco.MjSpec``, its mesh geoms and
mesh assets are deleted, and its position servos are replaced by torque motors with the same force
limits (23.7 N m at abduction and hip, 35.55 N m at the knee) for the torque-level controller of
``sim.robots.go1.trot``. Install the model source with::

    pip install --no-deps playground==0.2.0

(``--no-deps``: the XML files are plain package data; the full install pulls brax, flax, orbax and
warp-lang, 1.6 GB, none of which is needed here. The package is located with
``importlib.util.find_spec`` and never imported.)

The scene adds what the file lacks: a floor and feet with the condition's friction, cylindrical
obstacles at exact positions (``SceneSpec.obstacle_height`` tall, 1 m in the Go1's arena, so that
the trunk-mounted LiDAR sees them; geom group ``OBSTACLE_GROUP``), boxes and walls, floor patches of
their own friction (thin boxes whose ``priority`` makes their friction the contact's, so a foot on
an oiled tarp slips whatever its own friction), a rough floor (a height field of round bumps up
to ``SceneSpec.bumps`` m, flat within ``FLAT_START`` m of the start so the robot stands up on
level ground; the LiDAR never sees the floor), the payload as
extra trunk mass (mass and inertia scaled, then ``mj_setConst``), and a standing start at the spec's
planar pose. Torques reach the motors through ``apply_torques``, which adds a DC motor's torque-
speed line up to the joint speed limits of Unitree's Go1 description. ``sim.lidar.MujocoLidar``
casts the LiDAR's rays from ``lidar_height``.

Contacts: every robot geom collides with the floor and with obstacles, never with another robot
geom; obstacles and walls do not collide with the floor. ``in_collision`` is any contact between
any robot geom (legs included) and an obstacle or a wall.

Rays are horizontal in the trunk's yaw frame: the scan is what a gimbal-levelled sensor would
read. A sensor bolted to the trunk tilts with it instead: at roll or pitch theta, a ray of range
r ends r sin(theta) above or below the sensor's height, so at the trot's usual 0.03-0.06 rad a
ray would hit the floor beyond h / sin(theta) (about 6-12 m from 0.37 m) and at the 0.15-0.2 rad
of hard turns and stops beyond about 2 m, reading spurious short ranges, and could pass over
obstacles lower than its own height. A real robot compensates with the IMU (discarding returns
whose end point lies below a floor threshold, or clipping them to max_range). Here the obstacles
are 1 m tall cylinders, so the only effect of the trunk's motion is the origin's height, which
bobs by about 1 cm.
"""

from __future__ import annotations

import functools
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numba
import numpy as np

from ocr_vn.utils import wrap_angle
from sim.arena import OBSTACLE_GROUP, ROBOT_GROUP, SceneSpec
from sim.movers import HIDDEN_Z

GO1_XML = "_src/locomotion/go1/xmls/go1_mjx_fullcollisions.xml"
INSTALL = "pip install --no-deps playground==0.2.0"

LEGS = ("FR", "FL", "RR", "RL")  # the model's leg order (joints, actuators, feet)
# the motors: torque limits of the model (= Unitree's Go1 description), and the joint speed limits of
# that description (30.1 rad/s at abduction and hip, 20.06 rad/s at the knee, URDF <limit velocity>)
TORQUE_LIMITS = np.array([23.7, 23.7, 35.55] * 4)  # N m
SPEED_LIMITS = np.array([30.1, 30.1, 20.06] * 4)  # rad/s
STAND_JOINTS = np.array([0.0, 0.9, -1.8] * 4)  # rad, abduction, hip, knee of every leg
FOOT_RADIUS = 0.023  # m, the foot spheres of the model
OBSTACLE_HEIGHT = 1.0  # m, the Go1 arena's obstacles (``SceneSpec.obstacle_height``), well above the LiDAR
# The LiDAR (a Slamtec RPLiDAR A2 in the paper's hardware, section VII) sits on the trunk's top
# plate: the trunk's collision cylinders reach 0.058 m above the trunk frame, the A2's scan plane is
# about 0.03 m above its base. An estimate from those two numbers, not a measured mounting.
LIDAR_MOUNT_Z = 0.09  # m above the trunk frame's origin
STAND_HEIGHT = 0.28  # m, the trunk frame's height when standing (the trot's ``GaitSpec.height``)
LIDAR_HEIGHT = STAND_HEIGHT + LIDAR_MOUNT_Z  # m, the scan plane when standing (``SceneSpec.lidar_height``)
FALL_HEIGHT = 0.15  # m, trunk origin height below which the robot has fallen (standing: ~0.28)
FALL_TILT = 0.8  # rad, angle between the trunk's z axis and the vertical past which it has fallen
# colours of the collision geoms (the file gives them none), for the video and the log: the trunk in
# the disc robot's blue, the legs dark so that they stand out against the floor and the obstacles
TRUNK_RGBA = (0.2, 0.4, 0.8, 1.0)
LEG_RGBA = (0.15, 0.15, 0.2, 1.0)
MOVER_RGBA = (0.85, 0.45, 0.2, 1.0)  # the movers in orange, apart from the grey standing obstacles

PATCH_RGBA = (0.45, 0.7, 0.95, 1.0)  # a floor patch of its own friction in light blue
TERRAIN_HALF = (10.0, 8.0)  # m, the rough floor's half-extent around the origin
TERRAIN_STEP = 0.05  # m between the height field's samples
FLAT_START = 0.8  # m, the rough floor is level within this distance of the start
BUMP_RADII = (0.15, 0.35)  # m, each bump a raised cosine of a radius in this range
BUMPS_PER_M2 = 1.5

# contype/conaffinity bits: robot geoms (1, 2) touch the floor and obstacles (2, 1), not each other;
# floor and obstacles (2, 1) do not touch each other
_ROBOT_BITS, _WORLD_BITS = (1, 2), (2, 1)


def go1_xml_path() -> Path:
    """The path of ``go1_mjx_fullcollisions.xml`` in the installed ``playground`` wheel.

    Raises:
        ModuleNotFoundError: if the wheel is not installed (the message names the pip command).
    """
    found = importlib.util.find_spec("mujoco_playground")
    if found is None or not found.submodule_search_locations:
        raise ModuleNotFoundError(
            f"the Go1 model comes from the playground wheel, which is not installed: run `{INSTALL}`"
        )
    path = Path(list(found.submodule_search_locations)[0]) / GO1_XML
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing; the Go1 model needs playground 0.2.0: `{INSTALL}`")
    return path


def go1_spec(friction: float = 1.0, timestep: float = 0.002) -> mujoco.MjSpec:
    """The Go1 as an ``MjSpec``: meshes removed, torque motors, feet of friction ``friction``.

    Args:
        friction: the feet's sliding friction coefficient mu (> 0).
        timestep: physics step, s (> 0).

    Returns:
        A spec with the trunk (free joint) at the origin and no floor; the caller adds the world.
    """
    if not friction > 0:
        raise ValueError(f"friction must be positive, got {friction}")
    if not timestep > 0:
        raise ValueError(f"timestep must be positive, got {timestep} s")
    spec = mujoco.MjSpec.from_file(str(go1_xml_path()))
    for geom in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH]:
        spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    spec.compiler.meshdir = ""
    # the file's options are tuned for MJX (one solver iteration, Euler without damping); on the
    # CPU, MuJoCo's defaults with the implicit-in-velocity integrator are stable at 2 ms
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.iterations = 50
    spec.option.ls_iterations = 20
    spec.option.disableflags = 0
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = _ROBOT_BITS
        geom.group = ROBOT_GROUP
        geom.rgba = LEG_RGBA
        if geom.name in LEGS:  # the foot spheres
            geom.friction = [friction, 0.005, 0.0001]
    for geom in spec.body("trunk").geoms:
        geom.rgba = TRUNK_RGBA
    for actuator in spec.actuators:
        limit = float(actuator.forcerange[1])
        actuator.set_to_motor()
        actuator.inheritrange = 0
        actuator.ctrlrange = [-limit, limit]
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-limit, limit]
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for sensor in list(spec.sensors):  # observation sensors of the learned policies; unused here
        spec.delete(sensor)
    return spec


def _add_world(spec: mujoco.MjSpec, scene: SceneSpec) -> None:
    """Adds the floor, the obstacles, the walls and the movers (mocap bodies) of ``scene`` to
    ``spec``'s world body."""
    world = spec.worldbody
    friction = [float(scene.friction), 0.005, 0.0001]
    if scene.bumps > 0:
        heights = bump_heights(scene)
        top = max(float(heights.max()), 1e-6)
        (ny, nx), (hx, hy) = heights.shape, TERRAIN_HALF
        spec.add_hfield(
            name="terrain",
            size=[hx, hy, top, 0.1],
            nrow=ny,
            ncol=nx,
            userdata=(heights / top).ravel().tolist(),
        )
        floor = world.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain", condim=3,
            friction=friction, rgba=[0.85, 0.85, 0.8, 1.0],
        )  # fmt: skip
    else:
        floor = world.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[30.0, 30.0, 0.1], condim=3,
            friction=friction, rgba=[0.85, 0.85, 0.8, 1.0],
        )  # fmt: skip
    floor.contype, floor.conaffinity = _WORLD_BITS
    for i, (cx, cy, hx, hy, mu) in enumerate(scene.patches):
        patch = world.add_geom(
            name=f"patch{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[cx, cy, -0.004], size=[hx, hy, 0.005],
            condim=3, friction=[float(mu), 0.005, 0.0001], priority=1, rgba=PATCH_RGBA,
        )  # fmt: skip
        patch.contype, patch.conaffinity = _WORLD_BITS
    h = float(scene.obstacle_height) / 2
    for i, (cx, cy, r) in enumerate(scene.circles):
        geom = world.add_geom(
            name=f"obstacle{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[cx, cy, h], size=[r, h, 0.0],
            group=OBSTACLE_GROUP, rgba=[0.55, 0.55, 0.6, 1.0],
        )  # fmt: skip
        geom.contype, geom.conaffinity = _WORLD_BITS
    for i, (px, py, sx, sy) in enumerate(scene.wall_boxes()):
        geom = world.add_geom(
            name=f"wall{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[px, py, h], size=[sx, sy, h],
            group=OBSTACLE_GROUP, rgba=[0.6, 0.5, 0.4, 1.0],
        )  # fmt: skip
        geom.contype, geom.conaffinity = _WORLD_BITS
    types = {"cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "box": mujoco.mjtGeom.mjGEOM_BOX}
    for name, kind, size in scene.mover_geoms(float(scene.obstacle_height)):
        body = world.add_body(name=name, mocap=True, pos=[0.0, 0.0, HIDDEN_Z])
        geom = body.add_geom(
            name=name, type=types[kind], pos=[0.0, 0.0, h], size=list(size), group=OBSTACLE_GROUP,
            rgba=MOVER_RGBA,
        )  # fmt: skip
        geom.contype, geom.conaffinity = _WORLD_BITS


def bump_heights(scene: SceneSpec) -> np.ndarray:
    """(ny, nx) m, read-only, the rough floor's heights on a ``TERRAIN_STEP`` grid over
    +-``TERRAIN_HALF``: the highest of raised-cosine bumps (``BUMPS_PER_M2``, radii in
    ``BUMP_RADII``, heights uniform up to ``scene.bumps``) drawn from ``scene.bumps_seed``, zero
    within ``FLAT_START`` of the start. Kept per floor: a scene's episodes share it."""
    return _bump_heights(
        float(scene.bumps), int(scene.bumps_seed), float(scene.start[0]), float(scene.start[1])
    )


@functools.lru_cache(maxsize=16)
def _bump_heights(bumps: float, seed: int, start_x: float, start_y: float) -> np.ndarray:
    hx, hy = TERRAIN_HALF
    x = np.linspace(-hx, hx, int(round(2 * hx / TERRAIN_STEP)) + 1)
    y = np.linspace(-hy, hy, int(round(2 * hy / TERRAIN_STEP)) + 1)
    gx, gy = np.meshgrid(x, y)
    rng = np.random.default_rng([seed, 11])
    count = int(BUMPS_PER_M2 * 4 * hx * hy)
    centres = rng.uniform((-hx, -hy), (hx, hy), (count, 2))
    radii, tops = rng.uniform(*BUMP_RADII, count), rng.uniform(0.0, bumps, count)
    heights = np.zeros_like(gx)
    for (cx, cy), r, top in zip(centres, radii, tops, strict=True):
        near = (np.abs(gx - cx) <= r) & (np.abs(gy - cy) <= r)
        d = np.hypot(gx[near] - cx, gy[near] - cy)
        heights[near] = np.maximum(
            heights[near], np.where(d < r, top * 0.5 * (1 + np.cos(np.pi * d / r)), 0.0)
        )
    heights[np.hypot(gx - start_x, gy - start_y) < FLAT_START] = 0.0
    heights.flags.writeable = False
    return heights


def yaw_of(quat: np.ndarray) -> float:
    """The yaw (rad, in [-pi, pi)) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return float(wrap_angle(float(yaw)))


@dataclass
class Go1Scene:
    """A compiled Go1 scene, standing at the spec's start pose.

    The interface is ``sim.types.Scene`` (``model``, ``data``, ``robot_body``, ``pose``,
    ``in_collision``) plus what a legged robot adds (``fallen``, ``lidar_height``).

    Attributes:
        spec: the scene description (``robot_radius`` is the filter's disc; the Go1's own geoms
            decide contacts).
        model, data: MuJoCo.
        robot_body: the trunk's body id (the LiDAR's excluded body; the root of the robot).
        robot_geoms: (k,) ids of every robot geom.
        obstacle_geoms: (n,) ids of obstacle and wall geoms.
        foot_geoms: (4,) geom ids of the feet, in ``LEGS`` order.
        foot_sites: (4,) site ids of the feet (sphere centres), in ``LEGS`` order.
    """

    spec: SceneSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    robot_body: int
    robot_geoms: np.ndarray
    obstacle_geoms: np.ndarray
    foot_geoms: np.ndarray
    foot_sites: np.ndarray
    _is_robot: list[bool] = field(init=False, repr=False)  # by geom id
    _is_obstacle: list[bool] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        robot_geoms, obstacle_geoms = set(self.robot_geoms.tolist()), set(self.obstacle_geoms.tolist())
        self._is_robot = [g in robot_geoms for g in range(self.model.ngeom)]
        self._is_obstacle = [g in obstacle_geoms for g in range(self.model.ngeom)]

    @classmethod
    def build(cls, spec: SceneSpec, timestep: float | None = None) -> Go1Scene:
        """Compiles the Go1 scene of ``spec``.

        Args:
            spec: obstacles, payload (kg on the trunk, total mass must stay positive), friction
                (floor and feet), start pose, walls. ``spec.timestep`` is used unless ``timestep``
                is given.
            timestep: physics step (s); the gait of ``sim.robots.go1.trot`` is tuned for 0.002.
        """
        if not spec.friction > 0:
            raise ValueError(f"friction must be positive, got {spec.friction}")
        if not spec.obstacle_height > LIDAR_HEIGHT + 0.1:
            raise ValueError(
                f"obstacle_height {spec.obstacle_height} m would let the Go1's LiDAR (about {LIDAR_HEIGHT} m "
                f"up) scan over them; the Go1 arena uses obstacle_height={OBSTACLE_HEIGHT}"
            )
        robot = go1_spec(spec.friction, spec.timestep if timestep is None else timestep)
        _add_world(robot, spec)
        model = robot.compile()
        trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        base_mass = float(model.body_mass[trunk])
        if base_mass + spec.payload <= 0:
            raise ValueError(f"trunk mass {base_mass} + payload {spec.payload} kg must be positive")
        # the payload rides on the trunk as a uniform scaling of its mass and inertia
        model.body_inertia[trunk] *= (base_mass + spec.payload) / base_mass
        model.body_mass[trunk] = base_mass + spec.payload
        data = mujoco.MjData(model)
        mujoco.mj_setConst(model, data)
        geom_id = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        robot_geoms = np.flatnonzero((model.geom_bodyid > 0) & (model.body_mocapid[model.geom_bodyid] < 0))
        scene = cls(
            spec,
            model,
            data,
            trunk,
            robot_geoms,
            np.array([geom_id(n) for n in spec.obstacle_names()], dtype=np.int64),
            np.array([geom_id(n) for n in LEGS], dtype=np.int64),
            np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in LEGS]),
        )
        scene.reset()
        return scene

    def reset(self) -> None:
        """Puts the robot at the start pose, standing with its feet on the floor, at rest."""
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        x, y, yaw = (float(v) for v in self.spec.start)
        data.qpos[:3] = (x, y, 0.4)
        data.qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        data.qpos[7:19] = STAND_JOINTS
        mujoco.mj_kinematics(model, data)
        lowest = float(data.site_xpos[self.foot_sites, 2].min())
        data.qpos[2] -= lowest - FOOT_RADIUS
        mujoco.mj_forward(model, data)

    @property
    def pose(self) -> np.ndarray:
        """(3,) the trunk's planar pose (x m, y m, yaw rad wrapped to [-pi, pi))."""
        return np.array([self.data.qpos[0], self.data.qpos[1], yaw_of(self.data.qpos[3:7])])

    @property
    def velocity(self) -> np.ndarray:
        """(3,) world-frame (vx m/s, vy m/s, yaw rate rad/s) of the trunk."""
        w_world = self.data.xmat[self.robot_body].reshape(3, 3) @ self.data.qvel[3:6]
        return np.array([self.data.qvel[0], self.data.qvel[1], w_world[2]])

    @property
    def lidar_height(self) -> float:
        """z (m) of the LiDAR's ray origins: the sensor on the trunk's top plate, at its current height."""
        return float(self.data.xpos[self.robot_body, 2] + LIDAR_MOUNT_Z)

    @property
    def tilt(self) -> float:
        """Angle (rad) between the trunk's z axis and the vertical."""
        return float(np.arccos(np.clip(self.data.xmat[self.robot_body, 8], -1.0, 1.0)))

    def fallen(self) -> bool:
        """Whether the trunk is below ``FALL_HEIGHT`` or tilted past ``FALL_TILT``."""
        return bool(self.data.xpos[self.robot_body, 2] < FALL_HEIGHT or self.tilt > FALL_TILT)

    def in_collision(self) -> bool:
        """Whether any robot geom touches an obstacle or a wall (call after mj_forward)."""
        n = self.data.ncon
        if n == 0:
            return False
        robot, obstacle = self._is_robot, self._is_obstacle
        # a handful of contacts (the stance feet): a Python loop beats numpy's fancy indexing
        return any(
            (robot[g1] and obstacle[g2]) or (robot[g2] and obstacle[g1])
            for g1, g2 in self.data.contact.geom[:n].tolist()
        )

    def torque_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(12,), (12,) the joint torques (N m) the motors can deliver at the current joint speeds.

        A DC motor's linear torque-speed line: the torque that drives a joint in its direction of
        motion falls from the limit at rest to zero at the speed limit; braking torque stays at the
        limit. Without it the torque motors would spin the knees past what the real ones can.
        """
        lo, hi = np.empty(12), np.empty(12)
        for j, speed in enumerate(self.data.qvel[6:18].tolist()):
            lo[j], hi[j] = motor_bounds(speed, TORQUE_LIMITS[j], SPEED_LIMITS[j])
        return lo, hi

    def apply_torques(self, tau: np.ndarray | list[float]) -> None:
        """Writes joint torques (12,) N m (``LEGS`` order, abduction, hip, knee) to the motors, clipped to
        ``torque_bounds``."""
        apply_motor_torques(np.asarray(tau, dtype=float), self.data.qvel, self.data.ctrl)

    def feet_in_contact(self) -> np.ndarray:
        """(4,) bool, whether each foot (``LEGS`` order) touches the floor."""
        n = self.data.ncon
        touching = np.zeros(4, dtype=bool)
        if n:
            geoms = np.concatenate([self.data.contact.geom1[:n], self.data.contact.geom2[:n]])
            touching = np.isin(self.foot_geoms, geoms)
        return touching


@numba.njit(cache=True)
def motor_bounds(speed: float, limit: float, top: float) -> tuple[float, float]:
    """(lowest, highest) torque N m a motor of torque ``limit`` and speed limit ``top`` delivers at
    joint ``speed`` rad/s (``Go1Scene.torque_bounds``)."""
    drive, brake = 1.0 - speed / top, 1.0 + speed / top
    high = limit * (0.0 if drive < 0.0 else 1.0 if drive > 1.0 else drive)
    low = -limit * (0.0 if brake < 0.0 else 1.0 if brake > 1.0 else brake)
    return low, high


@numba.njit(cache=True)
def apply_motor_torques(tau: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
    """Writes ``tau`` (12,) N m into ``ctrl`` (12,), clipped to the motors' bounds at the leg joints'
    speeds ``qvel[6:18]`` (``Go1Scene.apply_torques``)."""
    for j in range(12):
        low, high = motor_bounds(qvel[6 + j], TORQUE_LIMITS[j], SPEED_LIMITS[j])
        t = tau[j]
        ctrl[j] = low if t < low else high if t > high else t
