"""What the Go1's trot knows of its trunk: the simulator's truth, or an estimate from an IMU and
the legs' kinematics (issue 22), at the physics rate.

Both sources answer ``read`` with the same quantities, in the frame the controller works in:
the trunk's rotation, position and world velocity, its body-frame angular velocity, the feet and
centre of mass in the world, the feet's world velocities, and the rotation that carries a force
from that frame into the true world frame (where the joint torques are computed).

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

import numpy as np

from sim.robots.go1.model import FOOT_RADIUS, Go1Scene

_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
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


@dataclass
class TrunkState:
    """One reading of the trunk, in the controller's frame (lists of Python floats).

    Attributes:
        rot: (9,) the trunk's rotation, row-major. pos: (3,) m. vel: (3,) m/s, world frame.
        omega: (3,) rad/s, body frame. feet: (4, 3) m, world. com: (3,) m, the robot's centre of mass.
        foot_velocities: (12,) m/s, the feet's world velocities, (x, y, z) per leg.
        to_world: (9,) row-major, the rotation from the controller's frame into the true world's
            (identity for the truth): a foot force f there is to_world f in MuJoCo's frame.
        joint_velocities: (12,) rad/s, the leg joints' velocities as measured.
    """

    rot: list[float]
    pos: list[float]
    vel: list[float]
    omega: list[float]
    feet: list[list[float]]
    com: list[float]
    foot_velocities: list[float]
    to_world: tuple[float, ...]
    joint_velocities: list[float]

    @property
    def yaw(self) -> float:
        """rad, the trunk's heading in the controller's frame."""
        return math.atan2(self.rot[3], self.rot[0])


class TrueState:
    """The simulator's truth (``read`` after ``mj_step1``, with the feet's Jacobians filled)."""

    estimated = False

    def __init__(self, scene: Go1Scene, jacobian: np.ndarray):
        self.scene, data = scene, scene.data
        self._qpos, self._qvel = data.qpos, data.qvel
        self._xmat, self._com = data.xmat[scene.robot_body], data.subtree_com[scene.robot_body]
        self._site_xpos, self._sites = data.site_xpos, scene.foot_sites.tolist()
        self._jacobian = jacobian

    def reset(self) -> None:
        """Nothing to reset: the truth has no memory."""

    def read(self, planted: tuple[int, ...]) -> TrunkState:
        """The truth now (``planted``, the legs whose feet stand still, is not needed)."""
        qvel = self._qvel.tolist()
        sites = self._site_xpos.tolist()
        return TrunkState(
            rot=self._xmat.tolist(),
            pos=self._qpos[:3].tolist(),
            vel=qvel[:3],
            omega=qvel[3:6],
            feet=[sites[s] for s in self._sites],
            com=self._com.tolist(),
            foot_velocities=(self._jacobian @ self._qvel).tolist(),
            to_world=_IDENTITY,
            joint_velocities=qvel[6:18],
        )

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
    """

    estimated = True
    _BLOCK = 500  # noise samples drawn at a time

    def __init__(self, scene: Go1Scene, jacobians: np.ndarray, sensors: SensorSpec, dt: float):
        self.scene, self.sensors, self.dt = scene, sensors, float(dt)
        data = scene.data
        self._qpos, self._qvel = data.qpos, data.qvel
        self._xmat, self._com = data.xmat[scene.robot_body], data.subtree_com[scene.robot_body]
        self._site_xpos, self._sites = data.site_xpos, scene.foot_sites.tolist()
        self.jacobians = jacobians
        self._leg_jacobians = jacobians[:, 6:18]  # (24, 12) on the leg joints
        self._gravity = float(-scene.model.opt.gravity[2])
        self._seed = _scene_seed(scene, sensors.seed)
        self.frame = (0.0, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        """Starts the estimate at the true state seen from ``frame`` (the robot is placed at a known
        pose at rest) and restarts the sensors' errors: every reset draws the same biases and noise."""
        s = self.sensors
        self._rng = np.random.default_rng(self._seed)
        x, y, yaw = self.frame
        half = 0.5 * yaw
        # the frame's rotation applied to the true attitude, position and velocity
        self._quat = _product([math.cos(half), 0.0, 0.0, math.sin(half)], self._qpos[3:7].tolist())
        c, s_ = math.cos(yaw), math.sin(yaw)
        (px, py, pz), (vx, vy, vz) = self._qpos[:3].tolist(), self._qvel[:3].tolist()
        self._pos = [x + c * px - s_ * py, y + s_ * px + c * py, pz]
        self._vel = [c * vx - s_ * vy, s_ * vx + c * vy, vz]
        self._offset = [0.0, 0.0]  # m/s^2, the horizontal acceleration offset (the estimate's frame)
        self._previous_true_vel = self._qvel[:3].tolist()
        biases = self._rng.standard_normal(6)
        self.gyro_bias, self.accel_bias = biases[:3] * s.gyro_bias, biases[3:] * s.accel_bias
        self._gyro_bias, self._accel_bias = self.gyro_bias.tolist(), self.accel_bias.tolist()
        self._imu_noise: list[list[float]] = []
        self._encoder_noise, self._drawn = np.zeros((0, 24)), 0
        self._rot = _rotation(self._quat)

    def _draw(self) -> tuple[list[float], np.ndarray]:
        """This sample's unit normals: (6,) gyro and accelerometer as floats, (24,) the encoders'
        12 angles and 12 velocities as an array."""
        if self._drawn == len(self._imu_noise):
            block = self._rng.standard_normal((self._BLOCK, 30))
            self._imu_noise, self._encoder_noise, self._drawn = block[:, :6].tolist(), block[:, 6:], 0
        k, self._drawn = self._drawn, self._drawn + 1
        return self._imu_noise[k], self._encoder_noise[k]

    def read(self, planted: tuple[int, ...]) -> TrunkState:
        """Takes this physics step's sensor samples, updates the estimate and returns it.

        Args:
            planted: the legs (indices into ``LEGS``) past the first 30 % of their stance over the
                last step, whose feet the leg odometry takes to be standing still.
        """
        s, dt, g = self.sensors, self.dt, self._gravity
        imu_noise, encoder_noise = self._draw()
        t = self._xmat.tolist()  # the true rotation, row-major
        qvel = self._qvel.tolist()
        true_pos = self._qpos[:3]
        # -- the sensors: the IMU at the trunk's origin (the specific force from the velocity's step)
        vel, previous = qvel[:3], self._previous_true_vel
        self._previous_true_vel = vel
        f0, f1, f2 = (vel[0] - previous[0]) / dt, (vel[1] - previous[1]) / dt, (vel[2] - previous[2]) / dt + g
        ab, an = self._accel_bias, s.accel_noise
        a0 = t[0] * f0 + t[3] * f1 + t[6] * f2 + ab[0] + an * imu_noise[3]
        a1 = t[1] * f0 + t[4] * f1 + t[7] * f2 + ab[1] + an * imu_noise[4]
        a2 = t[2] * f0 + t[5] * f1 + t[8] * f2 + ab[2] + an * imu_noise[5]
        gb, gn = self._gyro_bias, s.gyro_noise
        wx, wy, wz = (qvel[3] + gb[0] + gn * imu_noise[0], qvel[4] + gb[1] + gn * imu_noise[1],
                      qvel[5] + gb[2] + gn * imu_noise[2])  # fmt: skip
        omega = [wx, wy, wz]
        # the joint encoders: rates, and the angles' error as the feet's offsets (first order)
        rates = self._qvel[6:18] + s.joint_velocity_noise * encoder_noise[12:]
        # -- attitude: gyro on the quaternion, Mahony's correction of roll and pitch
        r = self._rot
        if s.tilt_gain:
            # the accelerometer less the turn's centripetal w x v (v in the body frame)
            v0, v1, v2 = self._vel
            bx = r[0] * v0 + r[3] * v1 + r[6] * v2
            by = r[1] * v0 + r[4] * v1 + r[7] * v2
            bz = r[2] * v0 + r[5] * v1 + r[8] * v2
            ax, ay, az = a0 - (wy * bz - wz * by), a1 - (wz * bx - wx * bz), a2 - (wx * by - wy * bx)
            norm = math.sqrt(ax * ax + ay * ay + az * az)
            if norm > 1e-6:
                k = s.tilt_gain / norm
                ux, uy, uz = r[6], r[7], r[8]  # the estimated "up" in the body frame
                wx, wy, wz = (
                    wx + k * (ay * uz - az * uy),
                    wy + k * (az * ux - ax * uz),
                    wz + k * (ax * uy - ay * ux),
                )
        self._quat = _integrate(self._quat, wx * dt, wy * dt, wz * dt)
        self._rot = r = _rotation(self._quat)
        # the rotation from the true world into the estimate's frame, R_hat R^T
        m = [
            r[0] * t[0] + r[1] * t[1] + r[2] * t[2], r[0] * t[3] + r[1] * t[4] + r[2] * t[5],
            r[0] * t[6] + r[1] * t[7] + r[2] * t[8], r[3] * t[0] + r[4] * t[1] + r[5] * t[2],
            r[3] * t[3] + r[4] * t[4] + r[5] * t[5], r[3] * t[6] + r[4] * t[7] + r[5] * t[8],
            r[6] * t[0] + r[7] * t[1] + r[8] * t[2], r[6] * t[3] + r[7] * t[4] + r[8] * t[5],
            r[6] * t[6] + r[7] * t[7] + r[8] * t[8],
        ]  # fmt: skip
        o0, o1, o2 = omega
        # the world's angular velocity, and the map p -> omega_world x (m p) + m u as one matrix
        w0 = r[0] * o0 + r[1] * o1 + r[2] * o2
        w1 = r[3] * o0 + r[4] * o1 + r[5] * o2
        w2 = r[6] * o0 + r[7] * o1 + r[8] * o2
        # -- the feet (4, 3): relative to the trunk in the estimate's frame, their motion and spin
        to_estimate = np.array(m).reshape(3, 3).T  # row vectors times this: m applied
        relative = (self._site_xpos[self._sites] - true_pos) @ to_estimate
        if s.joint_noise:
            offsets = self._leg_jacobians[:12] @ (s.joint_noise * encoder_noise[:12])
            relative += offsets.reshape(4, 3) @ to_estimate
        joint = (self._leg_jacobians @ rates).reshape(8, 3) @ to_estimate  # motion (4 rows), spin (4)
        spin_of_trunk = np.array([[0.0, w2, -w1], [-w2, 0.0, w0], [w1, -w0, 0.0]])  # p @ it = w x p
        motion = relative @ spin_of_trunk + joint[:4]
        feet_rel, foot_motion = relative.tolist(), motion.tolist()
        # -- velocity: the accelerometer integrated, pulled towards the leg odometry
        offset = self._offset
        v0 = self._vel[0] + (r[0] * a0 + r[1] * a1 + r[2] * a2 + offset[0]) * dt
        v1 = self._vel[1] + (r[3] * a0 + r[4] * a1 + r[5] * a2 + offset[1]) * dt
        v2 = self._vel[2] + (r[6] * a0 + r[7] * a1 + r[8] * a2 - g) * dt
        if planted and s.velocity_gain:  # horizontal only: the feet sink into MuJoCo's soft floor
            # a planted foot rolls: its contact point, not its centre, stands still, so the trunk
            # moves at -(the centre's motion) + rho (spin_y, -spin_x), the foot's spin in the world
            spins = joint[4:].tolist()
            odometry_x = odometry_y = 0.0
            for i in planted:
                odometry_x += ROLLING_RADIUS * (w1 + spins[i][1]) - foot_motion[i][0]
                odometry_y -= ROLLING_RADIUS * (w0 + spins[i][0]) + foot_motion[i][1]
            n = len(planted)
            residual_x, residual_y = odometry_x / n - v0, odometry_y / n - v1
            gain, integral = s.velocity_gain * dt, s.offset_gain * dt
            v0, v1 = v0 + gain * residual_x, v1 + gain * residual_y
            offset[0] += integral * residual_x
            offset[1] += integral * residual_y
        # -- position: dead reckoning in x and y; z by a second-order complementary filter towards
        # the planted feet's height below the trunk (critically damped at height_bandwidth)
        p0, p1, p2 = self._pos[0] + v0 * dt, self._pos[1] + v1 * dt, self._pos[2] + v2 * dt
        if planted and s.height_bandwidth:
            height = FOOT_RADIUS - sum(feet_rel[i][2] for i in planted) / len(planted)
            error, bandwidth = height - p2, s.height_bandwidth
            p2 += 2.0 * bandwidth * dt * error
            v2 += bandwidth * bandwidth * dt * error
        self._vel, self._pos = [v0, v1, v2], [p0, p1, p2]
        c0, c1, c2 = (self._com - true_pos).tolist()
        return TrunkState(
            rot=r,
            pos=[p0, p1, p2],
            vel=[v0, v1, v2],
            omega=omega,
            feet=[[p0 + x, p1 + y, p2 + z] for x, y, z in feet_rel],
            com=[
                p0 + m[0] * c0 + m[1] * c1 + m[2] * c2,
                p1 + m[3] * c0 + m[4] * c1 + m[5] * c2,
                p2 + m[6] * c0 + m[7] * c1 + m[8] * c2,
            ],  # fmt: skip
            foot_velocities=[e for x, y, z in foot_motion for e in (v0 + x, v1 + y, v2 + z)],
            to_world=(m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]),
            joint_velocities=rates.tolist(),
        )

    @property
    def pose(self) -> np.ndarray:
        """(3,) the estimated planar pose (x m, y m, yaw rad)."""
        r = self._rot
        return np.array([self._pos[0], self._pos[1], math.atan2(r[3], r[0])])


def _integrate(q: list[float], ax: float, ay: float, az: float) -> list[float]:
    """The unit quaternion (w, x, y, z) q turned by the body-frame rotation vector (ax, ay, az) rad,
    q (x) exp(a / 2), as MuJoCo's ``mju_quatIntegrate``; normalised."""
    angle = math.sqrt(ax * ax + ay * ay + az * az)
    if angle < 1e-15:
        return list(q)
    half = 0.5 * angle
    k = math.sin(half) / angle
    dw, dx, dy, dz = math.cos(half), ax * k, ay * k, az * k
    out = _product(q, [dw, dx, dy, dz])
    norm = math.sqrt(sum(e * e for e in out))
    return [e / norm for e in out]


def _product(q: list[float], p: list[float]) -> list[float]:
    """The quaternion product q (x) p, both (w, x, y, z)."""
    w, x, y, z = q
    dw, dx, dy, dz = p
    return [
        w * dw - x * dx - y * dy - z * dz,
        w * dx + x * dw + y * dz - z * dy,
        w * dy - x * dz + y * dw + z * dx,
        w * dz + x * dy - y * dx + z * dw,
    ]


def _rotation(q: list[float]) -> list[float]:
    """(9,) the row-major rotation matrix of the unit quaternion q (w, x, y, z)."""
    w, x, y, z = q
    return [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
