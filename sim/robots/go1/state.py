"""What the Go1's trot knows of its trunk: the simulator's truth, or an estimate from an IMU and
the legs' kinematics (docs/decisions/go1-state-estimate.md), at the physics rate.

Both sources answer ``read`` with the same quantities (a ``TrunkState``, views into one array),
in the frame the controller works in: the trunk's rotation, position and world velocity, its
body-frame angular velocity, the feet and centre of mass in the world, the feet's world
velocities, and the rotation that carries a force from that frame into the true world frame
(where the joint torques are computed). Both run compiled (numba), as the trot does.

``EstimatedState`` sees only what a Go1 measures: a gyroscope and an accelerometer at the trunk's
origin (white noise, and a bias drawn per episode: what is left after calibrating at rest), the
joint encoders (angle and velocity noise) and which feet the gait has put in stance. It runs

- attitude: the gyro integrated on the unit quaternion, with a Mahony (proportional) correction of
  roll and pitch towards the accelerometer's gravity direction, after taking out the centripetal
  part w x v of a turn (which would otherwise read as roll); yaw is the gyro's alone, so it drifts
  with the gyro's bias, as on a robot without a magnetometer;
- velocity: the accelerometer's specific force rotated into the world, less gravity, integrated
  and pulled towards the leg odometry: the horizontal velocity at which the trunk must move for
  the stance feet's contact points to stand still, -(w x r + J qdot) plus the foot sphere's
  rolling, averaged over the feet past the first 30 % of their stance;
- position: the velocity integrated in x and y (dead reckoning: it drifts with slip and noise);
  the height and vertical velocity pulled towards the stance feet's height below the trunk (the
  floor is flat; vertical leg odometry is not used, since the feet sink up to 2 cm into MuJoCo's
  soft floor and rise through the stance).

With noiseless sensors and zero gains the estimate integrates exactly as MuJoCo's step does (the
velocity first, then the pose with the new velocity), and so equals the truth carried into its frame
to rounding (``tests/test_go1_state.py``, with the estimate's frame turned off the world's so that every frame
change shows). What still comes from the simulator: the legs' kinematics, Jacobians and centre of
mass at the true joint angles (the encoders' angle error enters the feet to first order through
the Jacobians, below 1e-6 m of second-order error for these errors; the centre of mass gets none),
the swing legs' gravity and Coriolis compensation (MuJoCo's ``qfrc_bias`` at the true state) and
the start (the estimate starts at the true state, at rest). The estimate read after a control
period is the one after its last IMU sample, one physics step before the period's end.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numba
import numpy as np

from sim.robots.go1.model import FOOT_RADIUS, Go1Scene

_SENSOR_STREAM = 22  # keeps the sensors' draws apart from other generators seeded by the scene
# m, the radius a stance foot rolls on: the sphere's 0.023 m less its sinking into MuJoCo's soft
# floor; fitted on straight walking at 1 m/s (0.020 m at mu 0.5 + 1 kg, 0.010 m at mu 1.5 - 1 kg,
# whose odometry biases of +0.065 and +0.029 m/s without it become +0.017 and -0.015 m/s)
ROLLING_RADIUS = 0.015


@dataclass(frozen=True)
class SensorSpec:
    """The Go1's proprioceptive sensors and the estimator's gains (SI units).

    Noise is per sample at the physics rate (500 Hz); biases are the standard deviations of a
    per-axis constant drawn once per episode.

    Attributes:
        gyro_noise: rad/s. gyro_bias: rad/s (what is left after calibrating at rest).
        accel_noise: m/s^2. accel_bias: m/s^2.
        joint_noise: rad, encoder angles. joint_velocity_noise: rad/s, encoder velocities.
        tilt_gain: 1/s, the Mahony correction of roll and pitch towards the accelerometer's
            gravity (low: the trot's trunk accelerations are not gravity; 0.1 leaves 0.009 rad RMS
            tilt error in 30 s of random twists, 1.0 leaves 0.03).
        velocity_gain: 1/s, the pull of the integrated horizontal velocity towards the leg odometry.
        offset_gain: 1/s^2, the integral of that pull: a horizontal acceleration offset (the
            accelerometer's bias and the gravity a tilt error leaks), so that the velocity carries
            no steady error while the heading holds and a standing robot's position does not creep
            away from its feet (the offset is kept in the world's axes, so in a turn the body-fixed
            bias rotates past it: about 0.002 m/s of error at 2 rad/s).
        height_bandwidth: rad/s, of the height's complementary filter towards the stance feet's.
        seed: mixed with the scene's description for the noise draws.
    """

    gyro_noise: float = 0.005
    gyro_bias: float = 0.001
    accel_noise: float = 0.05
    accel_bias: float = 0.02
    joint_noise: float = 0.0005
    joint_velocity_noise: float = 0.05
    tilt_gain: float = 0.1
    velocity_gain: float = 10.0
    offset_gain: float = 2.0
    height_bandwidth: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if name != "seed" and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SensorSpec.{name} must be a finite number >= 0, got {value}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"SensorSpec.seed must be an integer >= 0, got {self.seed!r}")


PERFECT_SENSORS = SensorSpec(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # dead reckoning, noiseless

# the layout of a reading (``TrunkState.values``)
ROT, POS, VEL, OMEGA, FEET, COM, FOOT_VEL, TO_WORLD, JOINT_VEL = 0, 9, 12, 15, 18, 30, 33, 45, 54
TRUNK_SIZE = 66


class TrunkState:
    """One reading of the trunk, in the controller's frame: views into ``values`` (66,) float64.

    Attributes:
        rot: (9,) the trunk's rotation, row-major. pos: (3,) m. vel: (3,) m/s, world frame.
        omega: (3,) rad/s, body frame. feet: (4, 3) m, world. com: (3,) m, the robot's centre of mass.
        foot_velocities: (12,) m/s, the feet's world velocities, (x, y, z) per leg.
        to_world: (9,) row-major, the rotation from the controller's frame into the true world's
            (identity for the truth): a foot force f there is to_world f in MuJoCo's frame.
        joint_velocities: (12,) rad/s, the leg joints' velocities as measured.
    """

    __slots__ = ("values",)

    def __init__(self, values: np.ndarray | None = None):
        self.values = np.zeros(TRUNK_SIZE) if values is None else values

    rot = property(lambda self: self.values[ROT:POS])
    pos = property(lambda self: self.values[POS:VEL])
    vel = property(lambda self: self.values[VEL:OMEGA])
    omega = property(lambda self: self.values[OMEGA:FEET])
    feet = property(lambda self: self.values[FEET:COM].reshape(4, 3))
    com = property(lambda self: self.values[COM:FOOT_VEL])
    foot_velocities = property(lambda self: self.values[FOOT_VEL:TO_WORLD])
    to_world = property(lambda self: self.values[TO_WORLD:JOINT_VEL])
    joint_velocities = property(lambda self: self.values[JOINT_VEL:TRUNK_SIZE])

    @property
    def yaw(self) -> float:
        """rad, the trunk's heading in the controller's frame."""
        return math.atan2(self.values[3], self.values[0])


class TrueState:
    """The simulator's truth (``read`` after ``mj_step1``, with the feet's Jacobians filled)."""

    estimated = False

    def __init__(self, scene: Go1Scene, jacobian: np.ndarray):
        self.scene, data = scene, scene.data
        self._arrays = (
            data.qpos, data.qvel, data.xmat[scene.robot_body], data.site_xpos,
            scene.foot_sites.astype(np.int64), data.subtree_com[scene.robot_body], jacobian,
        )  # fmt: skip
        self.reading = TrunkState()

    def reset(self) -> None:
        """Nothing to reset: the truth has no memory."""

    def read(self, planted: np.ndarray) -> TrunkState:
        """The truth now (``planted``, the legs whose feet stand still, is not needed)."""
        _read_truth(*self._arrays, self.reading.values)
        return self.reading

    @property
    def pose(self) -> np.ndarray:
        """(3,) the planar pose (x m, y m, yaw rad): the scene's."""
        return self.scene.pose


def _scene_seed(scene: Go1Scene, seed: int) -> list[int]:
    """Entropy for the noise from the scene's description, so that every episode of a scene (in
    any engine, any process) draws the same sensor noise."""
    spec = scene.spec
    digest = hashlib.sha256()
    for part in (spec.obstacles, spec.start, (spec.payload, spec.friction)):
        digest.update(np.ascontiguousarray(part, dtype=np.float64).tobytes())
    return [int.from_bytes(digest.digest()[:8], "little"), int(seed), _SENSOR_STREAM]


# the layout of the estimate's memory (``EstimatedState.memory``)
QUAT, E_POS, E_VEL, OFFSET, TRUE_VEL, E_ROT, GYRO_BIAS, ACCEL_BIAS, MEMORY_SIZE = (
    0,
    4,
    7,
    10,
    12,
    15,
    24,
    27,
    30,
)


class EstimatedState:
    """The trunk's state estimated from the IMU and the legs (see the module docstring).

    Args:
        scene: the Go1's scene (sensors read its truth and add their errors).
        jacobians: (24, nv) the feet's translational (rows 0-11) and rotational (12-23) Jacobians,
            filled by the controller each step.
        sensors: noise and gains.
        dt: s, the physics step (the sensors' sample period).

    Attributes:
        jacobians: the (24, nv) array the controller fills.
        frame: (x m, y m, yaw rad), the estimate's frame in the world: ``reset`` starts the
            estimate at the true state seen from it (odometry that starts where the robot stands
            has the robot's start pose here; (0, 0, 0), the default, is the world's frame, which
            the benchmark's goals are given in).
        gyro_bias, accel_bias: (3,) rad/s and m/s^2, this episode's sensor biases (body frame).
        memory: (30,) the estimate between steps (layout: ``QUAT`` ... ``ACCEL_BIAS``), which the
            compiled step updates in place.
        reading: the ``TrunkState`` that ``read`` fills and returns (the same object every step).
    """

    estimated = True
    _BLOCK = 500  # noise samples drawn at a time

    def __init__(self, scene: Go1Scene, jacobians: np.ndarray, sensors: SensorSpec, dt: float):
        self.scene, self.sensors, self.dt = scene, sensors, float(dt)
        data = scene.data
        self.jacobians = jacobians
        s = sensors
        # the compiled step's constants, in the order ``_estimate`` unpacks them
        self._settings = np.array(
            (s.gyro_noise, s.accel_noise, s.joint_noise, s.joint_velocity_noise, s.tilt_gain,
             s.velocity_gain, s.offset_gain, s.height_bandwidth, self.dt,
             float(-scene.model.opt.gravity[2]), ROLLING_RADIUS, FOOT_RADIUS)
        )  # fmt: skip
        self._arrays = (
            data.qpos, data.qvel, data.xmat[scene.robot_body], data.site_xpos,
            scene.foot_sites.astype(np.int64), data.subtree_com[scene.robot_body],
            jacobians,
        )  # fmt: skip
        self.memory = np.zeros(MEMORY_SIZE)
        self.reading = TrunkState()
        self._seed = _scene_seed(scene, sensors.seed)
        self.frame = (0.0, 0.0, 0.0)
        self.reset()

    @property
    def gyro_bias(self) -> np.ndarray:
        """(3,) rad/s, a view into ``memory``."""
        return self.memory[GYRO_BIAS:ACCEL_BIAS]

    @property
    def accel_bias(self) -> np.ndarray:
        """(3,) m/s^2, a view into ``memory``."""
        return self.memory[ACCEL_BIAS:MEMORY_SIZE]

    def reset(self) -> None:
        """Starts the estimate at the true state seen from ``frame`` (the robot is placed at a known
        pose at rest) and restarts the sensors' errors: every reset draws the same biases and noise."""
        qpos, qvel = self.scene.data.qpos, self.scene.data.qvel
        self._rng = np.random.default_rng(self._seed)
        x, y, yaw = self.frame
        half = 0.5 * yaw
        m = self.memory
        # the frame's rotation applied to the true attitude, position and velocity
        m[QUAT:E_POS] = _product(math.cos(half), 0.0, 0.0, math.sin(half), *qpos[3:7].tolist())
        c, s = math.cos(yaw), math.sin(yaw)
        (px, py, pz), (vx, vy, vz) = qpos[:3].tolist(), qvel[:3].tolist()
        m[E_POS:E_VEL] = (x + c * px - s * py, y + s * px + c * py, pz)
        m[E_VEL:OFFSET] = (c * vx - s * vy, s * vx + c * vy, vz)
        m[OFFSET:TRUE_VEL] = 0.0  # m/s^2, the horizontal acceleration offset (the estimate's frame)
        m[TRUE_VEL:E_ROT] = qvel[:3]
        m[E_ROT:GYRO_BIAS] = _rotation(*m[QUAT:E_POS].tolist())
        biases = self._rng.standard_normal(6)
        m[GYRO_BIAS:ACCEL_BIAS] = biases[:3] * self.sensors.gyro_bias
        m[ACCEL_BIAS:MEMORY_SIZE] = biases[3:] * self.sensors.accel_bias
        self._noise, self._drawn = np.zeros((0, 30)), 0

    def _draw(self) -> np.ndarray:
        """(30,) this sample's unit normals: gyro (3), accelerometer (3), then the encoders' 12
        angles and 12 velocities."""
        if self._drawn == len(self._noise):
            self._noise, self._drawn = self._rng.standard_normal((self._BLOCK, 30)), 0
        self._drawn += 1
        return self._noise[self._drawn - 1]

    def read(self, planted: np.ndarray) -> TrunkState:
        """Takes this physics step's sensor samples, updates the estimate and returns it.

        Args:
            planted: (4,) 1.0 for the legs (``LEGS`` order) past the first 30 % of their stance over
                the last step, whose feet the leg odometry takes to be standing still, else 0.0.
        """
        _estimate(self.memory, self._settings, self._draw(), *self._arrays, planted, self.reading.values)
        return self.reading

    @property
    def pose(self) -> np.ndarray:
        """(3,) the estimated planar pose (x m, y m, yaw rad)."""
        m = self.memory
        return np.array([m[E_POS], m[E_POS + 1], math.atan2(m[E_ROT + 3], m[E_ROT])])


@numba.njit(cache=True)
def _read_truth(qpos, qvel, xmat, site_xpos, sites, com, jacobian, out) -> None:
    """``TrueState.read`` into ``out`` (66,)."""
    out[ROT:POS] = xmat
    out[POS:VEL] = qpos[:3]
    out[VEL:OMEGA] = qvel[:3]
    out[OMEGA:FEET] = qvel[3:6]
    for i in range(4):
        out[FEET + 3 * i : FEET + 3 * i + 3] = site_xpos[sites[i]]
    out[COM:FOOT_VEL] = com
    for row in range(12):
        total = 0.0
        for k in range(qvel.shape[0]):
            total += jacobian[row, k] * qvel[k]
        out[FOOT_VEL + row] = total
    out[TO_WORLD:JOINT_VEL] = 0.0
    for i in range(3):
        out[TO_WORLD + 4 * i] = 1.0
    out[JOINT_VEL:TRUNK_SIZE] = qvel[6:18]


@numba.njit(cache=True)
def _estimate(
    memory, settings, noise, qpos, qvel, xmat, site_xpos, sites, com, jacobians, planted, out
) -> None:
    """``EstimatedState.read``: one physics step of the estimator on ``memory``, the reading into ``out``."""
    gyro_noise, accel_noise, joint_noise, rate_noise, tilt_gain = (
        settings[0],
        settings[1],
        settings[2],
        settings[3],
        settings[4],
    )
    velocity_gain, offset_gain, bandwidth, dt, g = (
        settings[5],
        settings[6],
        settings[7],
        settings[8],
        settings[9],
    )
    rolling, foot_radius = settings[10], settings[11]
    t = xmat  # the true rotation, row-major
    # -- the sensors: the IMU at the trunk's origin (the specific force from the velocity's step)
    f0 = (qvel[0] - memory[TRUE_VEL]) / dt
    f1 = (qvel[1] - memory[TRUE_VEL + 1]) / dt
    f2 = (qvel[2] - memory[TRUE_VEL + 2]) / dt + g
    memory[TRUE_VEL:E_ROT] = qvel[:3]
    ab = memory[ACCEL_BIAS:MEMORY_SIZE]
    a0 = t[0] * f0 + t[3] * f1 + t[6] * f2 + ab[0] + accel_noise * noise[3]
    a1 = t[1] * f0 + t[4] * f1 + t[7] * f2 + ab[1] + accel_noise * noise[4]
    a2 = t[2] * f0 + t[5] * f1 + t[8] * f2 + ab[2] + accel_noise * noise[5]
    gb = memory[GYRO_BIAS:ACCEL_BIAS]
    o0 = qvel[3] + gb[0] + gyro_noise * noise[0]
    o1 = qvel[4] + gb[1] + gyro_noise * noise[1]
    o2 = qvel[5] + gb[2] + gyro_noise * noise[2]
    wx, wy, wz = o0, o1, o2
    # the joint encoders: rates, and the angles' error as the feet's offsets (first order)
    rates = np.empty(12)
    for j in range(12):
        rates[j] = qvel[6 + j] + rate_noise * noise[18 + j]
    # -- attitude: gyro on the quaternion, Mahony's correction of roll and pitch
    r = memory[E_ROT:GYRO_BIAS]
    if tilt_gain:
        # the accelerometer less the turn's centripetal w x v (v in the body frame)
        v0, v1, v2 = memory[E_VEL], memory[E_VEL + 1], memory[E_VEL + 2]
        bx = r[0] * v0 + r[3] * v1 + r[6] * v2
        by = r[1] * v0 + r[4] * v1 + r[7] * v2
        bz = r[2] * v0 + r[5] * v1 + r[8] * v2
        ax, ay, az = a0 - (wy * bz - wz * by), a1 - (wz * bx - wx * bz), a2 - (wx * by - wy * bx)
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm > 1e-6:
            k = tilt_gain / norm
            ux, uy, uz = r[6], r[7], r[8]  # the estimated "up" in the body frame
            wx, wy, wz = (
                wx + k * (ay * uz - az * uy),
                wy + k * (az * ux - ax * uz),
                wz + k * (ax * uy - ay * ux),
            )
    q = _integrate(memory[0], memory[1], memory[2], memory[3], wx * dt, wy * dt, wz * dt)
    turned = _rotation(q[0], q[1], q[2], q[3])
    for i in range(4):
        memory[QUAT + i] = q[i]
    for i in range(9):
        memory[E_ROT + i] = turned[i]  # r, a view of these, is the new rotation from here on
    # the rotation from the true world into the estimate's frame, R_hat R^T
    m = np.empty(9)
    for i in range(3):
        for j in range(3):
            m[3 * i + j] = r[3 * i] * t[3 * j] + r[3 * i + 1] * t[3 * j + 1] + r[3 * i + 2] * t[3 * j + 2]
    # the world's angular velocity
    w0 = r[0] * o0 + r[1] * o1 + r[2] * o2
    w1 = r[3] * o0 + r[4] * o1 + r[5] * o2
    w2 = r[6] * o0 + r[7] * o1 + r[8] * o2
    # -- the feet (4, 3): relative to the trunk in the estimate's frame, their motion and spin
    legs = jacobians[:, 6:18]
    relative = np.empty((4, 3))
    motion = np.empty((4, 3))
    spins = np.empty((4, 3))
    delta = np.empty(3)
    moved = np.empty(24)
    for row in range(24):
        total = 0.0
        for k in range(12):
            total += legs[row, k] * rates[k]
        moved[row] = total
    for i in range(4):
        site = sites[i]
        for c in range(3):
            delta[c] = site_xpos[site, c] - qpos[c]
            if joint_noise:
                offset = 0.0
                for k in range(12):
                    offset += legs[3 * i + c, k] * (joint_noise * noise[6 + k])
                delta[c] += offset
        lin, spin = moved[3 * i : 3 * i + 3], moved[12 + 3 * i : 15 + 3 * i]
        for c in range(3):
            relative[i, c] = m[3 * c] * delta[0] + m[3 * c + 1] * delta[1] + m[3 * c + 2] * delta[2]
            motion[i, c] = m[3 * c] * lin[0] + m[3 * c + 1] * lin[1] + m[3 * c + 2] * lin[2]
            spins[i, c] = m[3 * c] * spin[0] + m[3 * c + 1] * spin[1] + m[3 * c + 2] * spin[2]
        px, py, pz = relative[i, 0], relative[i, 1], relative[i, 2]
        motion[i, 0] += w1 * pz - w2 * py  # omega_world x p
        motion[i, 1] += w2 * px - w0 * pz
        motion[i, 2] += w0 * py - w1 * px
    # -- velocity: the accelerometer integrated, pulled towards the leg odometry
    v0 = memory[E_VEL] + (r[0] * a0 + r[1] * a1 + r[2] * a2 + memory[OFFSET]) * dt
    v1 = memory[E_VEL + 1] + (r[3] * a0 + r[4] * a1 + r[5] * a2 + memory[OFFSET + 1]) * dt
    v2 = memory[E_VEL + 2] + (r[6] * a0 + r[7] * a1 + r[8] * a2 - g) * dt
    n = 0
    for i in range(4):
        if planted[i] > 0.0:
            n += 1
    if n and velocity_gain:  # horizontal only: the feet sink into MuJoCo's soft floor
        # a planted foot rolls: its contact point, not its centre, stands still, so the trunk
        # moves at -(the centre's motion) + rho (spin_y, -spin_x), the foot's spin in the world
        odometry_x = odometry_y = 0.0
        for i in range(4):
            if planted[i] > 0.0:
                odometry_x += rolling * (w1 + spins[i, 1]) - motion[i, 0]
                odometry_y -= rolling * (w0 + spins[i, 0]) + motion[i, 1]
        residual_x, residual_y = odometry_x / n - v0, odometry_y / n - v1
        gain, integral = velocity_gain * dt, offset_gain * dt
        v0, v1 = v0 + gain * residual_x, v1 + gain * residual_y
        memory[OFFSET] += integral * residual_x
        memory[OFFSET + 1] += integral * residual_y
    # -- position: dead reckoning in x and y; z by a second-order complementary filter towards
    # the planted feet's height below the trunk (critically damped at height_bandwidth)
    p0, p1, p2 = memory[E_POS] + v0 * dt, memory[E_POS + 1] + v1 * dt, memory[E_POS + 2] + v2 * dt
    if n and bandwidth:
        depth = 0.0
        for i in range(4):
            if planted[i] > 0.0:
                depth += relative[i, 2]
        error = foot_radius - depth / n - p2
        p2 += 2.0 * bandwidth * dt * error
        v2 += bandwidth * bandwidth * dt * error
    memory[E_VEL], memory[E_VEL + 1], memory[E_VEL + 2] = v0, v1, v2
    memory[E_POS], memory[E_POS + 1], memory[E_POS + 2] = p0, p1, p2
    # -- the reading, in the estimate's frame
    out[ROT:POS] = memory[E_ROT:GYRO_BIAS]
    out[POS], out[POS + 1], out[POS + 2] = p0, p1, p2
    out[VEL], out[VEL + 1], out[VEL + 2] = v0, v1, v2
    out[OMEGA], out[OMEGA + 1], out[OMEGA + 2] = o0, o1, o2
    for i in range(4):
        out[FEET + 3 * i], out[FEET + 3 * i + 1], out[FEET + 3 * i + 2] = (
            p0 + relative[i, 0],
            p1 + relative[i, 1],
            p2 + relative[i, 2],
        )
        out[FOOT_VEL + 3 * i] = v0 + motion[i, 0]
        out[FOOT_VEL + 3 * i + 1] = v1 + motion[i, 1]
        out[FOOT_VEL + 3 * i + 2] = v2 + motion[i, 2]
    c0, c1, c2 = com[0] - qpos[0], com[1] - qpos[1], com[2] - qpos[2]
    for c in range(3):
        out[COM + c] = out[POS + c] + m[3 * c] * c0 + m[3 * c + 1] * c1 + m[3 * c + 2] * c2
    for i in range(3):
        for j in range(3):
            out[TO_WORLD + 3 * i + j] = m[3 * j + i]  # m^T
    out[JOINT_VEL:TRUNK_SIZE] = rates


@numba.njit(cache=True)
def _integrate(w, x, y, z, ax, ay, az):
    """The unit quaternion (w, x, y, z) turned by the body-frame rotation vector (ax, ay, az) rad,
    q (x) exp(a / 2), as MuJoCo's ``mju_quatIntegrate``; normalised; a 4-tuple."""
    angle = math.sqrt(ax * ax + ay * ay + az * az)
    if angle < 1e-15:
        return (w, x, y, z)
    half = 0.5 * angle
    k = math.sin(half) / angle
    ow, ox, oy, oz = _product(w, x, y, z, math.cos(half), ax * k, ay * k, az * k)
    norm = math.sqrt(ow * ow + ox * ox + oy * oy + oz * oz)
    return (ow / norm, ox / norm, oy / norm, oz / norm)


@numba.njit(cache=True)
def _product(w, x, y, z, dw, dx, dy, dz):
    """The quaternion product q (x) p, both (w, x, y, z); a 4-tuple."""
    return (
        w * dw - x * dx - y * dy - z * dz,
        w * dx + x * dw + y * dz - z * dy,
        w * dy - x * dz + y * dw + z * dx,
        w * dz + x * dy - y * dx + z * dw,
    )


@numba.njit(cache=True)
def _rotation(w, x, y, z):
    """(9,) the row-major rotation matrix of the unit quaternion (w, x, y, z), as a tuple."""
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip
