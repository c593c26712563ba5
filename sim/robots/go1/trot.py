"""A model-based trot for the Go1 that tracks a twist (v, w) (issue 15; the analogue of Unitree's MPC).

Everything runs at the physics rate (500 Hz at the default 2 ms step), on Python floats (the vectors
are 3-vectors, too small for numpy's per-call overhead to pay), with numpy for the feet's Jacobians:

1. Command shaping: the twist is clipped to the box [0, v_max] x [-w_max, w_max], the speed is
   lowered where a turn's centripetal acceleration v |w| would pass ``GaitSpec.lateral_accel``
   (the turn is never reduced: turning is what a safety filter relies on), and both are
   rate-limited (``GaitSpec.accel``, ``GaitSpec.yaw_accel``); the shaped command is what the trunk
   is asked to do.
2. Gait scheduler: a trot (diagonal pairs FR+RL and FL+RR) of period ``GaitSpec.period`` and duty
   0.5. With a zero command and a trunk nearly at rest, the robot stands on all four feet at the next
   touchdown, and trots again from a standstill when a command arrives.
3. Trunk control: a PD on the trunk's height, attitude, planar velocity and (lightly) on the
   position and yaw obtained by integrating the shaped command gives the desired centroidal wrench,
   m (a_des + g) and I alpha_des, with the nominal mass and composite inertia (the payload is not
   known to the controller).
4. Stance forces: the ground reaction forces of the stance feet that best produce that wrench,
   each a non-negative combination of the four edges of a friction pyramid of ``GaitSpec.mu``
   (a friction cone the forces cannot leave): a non-negative least-squares problem (a QP) solved
   by the Lawson-Hanson routine of ``scipy.optimize.nnls``, mapped to joint torques by tau = -J^T f.
5. Swing legs: Raibert foot placement with velocity feedback, x_td = hip_td + v T_st / 2 +
   k (v - v_cmd) + centripetal term, on a smooth lift-and-place trajectory tracked by a Cartesian
   PD through J^T plus gravity and Coriolis compensation of the leg.

The state comes from ``sim.robots.go1.state``: by default an estimate from the IMU (gyro and
accelerometer with noise and bias) and the legs' kinematics and encoders, as a real Go1's; with
``sensors=None`` the simulator's truth.
Torques pass through ``Go1Scene.apply_torques``: the motors' torque limits and a DC-motor
torque-speed line up to the joints' rated speeds.

Measured (``bench/bench_go1.py``, +1 kg, mu 0.5 and 1.5; steady state after 2 s): straight, the
trot holds every v in [0, 2] m/s within 0.01 m/s; in place, every |w| <= 2 rad/s; while walking,
(v, w) is tracked within about 0.05 where v |w| <= 2 m/s^2, and beyond that the speed gives way
(v = 2 / |w|: 1.0 m/s at 2 rad/s, 1.3 m/s at 1.5 rad/s). The rectangle tracked everywhere is
v in [0, 1] m/s x |w| <= 2 rad/s. Transients follow the rate limits (2 m/s^2, 6 rad/s^2), and the
trot itself makes the yaw rate wobble by about +-0.15 rad/s at the step frequency (all of these on
the true state). Speed (``bench/bench_go1.py --policies go1 go1_true_state``, one thread, a 2-core
x86_64, medians of three): whole episodes at 17.6x real time unfiltered and 15.4x under the CBF on
the state estimate, 27.9x and 23.0x on the true state.

Two gaits of this controller are registered (``sim.robots.POLICIES``): ``TROT`` (``go1``, the
defaults above) and ``SLOW_TROT`` (``go1_slow``): a 0.4 s cycle, the box v in [0, 0.8] m/s x
|w| <= 1.5 rad/s and rate limits of 0.8 m/s^2 and 2.5 rad/s^2. Measured by
``bench/bench_go1_gaits.py`` (steps from standing to the top of each box, at mu 0.5 with +1 kg
and mu 1.5 with -1 kg): both hold their box's corners within 0.04 after 2 s; the 90 % rise time
of the speed is 0.60-0.82 s for ``go1`` and 0.98-1.10 s for ``go1_slow``, of the yaw rate
0.40-0.42 s against 0.62 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize._slsqplib import nnls as lawson_hanson  # scipy >= 1.16

from ocr_vn.spec import ControlBox
from ocr_vn.utils import wrap_angle
from sim.robots.go1.model import FOOT_RADIUS, STAND_HEIGHT, Go1Scene
from sim.robots.go1.state import EstimatedState, SensorSpec, TrueState, TrunkState

GRAVITY = 9.81
# (4, 2) m, nominal foot positions under the hips in the trunk frame (x, y; z = 0)
HIP_OFFSETS = ((0.1881, -0.12675), (0.1881, 0.12675), (-0.1881, -0.12675), (-0.1881, 0.12675))
# the trot's diagonal pairs (indices into LEGS): FR and RL swing in the first half of the cycle
PAIR_A, PAIR_B = (0, 3), (1, 2)
ALL_LEGS = (0, 1, 2, 3)
PLANTED_AFTER = 0.3  # the fraction of a stance after which its feet stand still (the leg odometry's)


@dataclass(frozen=True)
class GaitSpec:
    """The trot's parameters (SI units).

    Attributes:
        period: s, one gait cycle (two steps); duty factor 0.5.
        height: m, the trunk frame's height above the floor.
        swing_height: m, foot clearance at mid-swing.
        mu: friction coefficient assumed by the force distribution (below the lowest floor, 0.5).
        v_max, v_min: m/s, the forward speed box the command is clipped to.
        w_max: rad/s, the yaw rate box |w| <= w_max.
        accel: m/s^2, rate limit of the shaped forward command.
        yaw_accel: rad/s^2, rate limit of the shaped yaw-rate command.
        raibert_gain: s, foot placement feedback on the velocity error.
        turn_gain: s^2, foot shift out of a turn per unit of v x w (m/s^2).
        lateral_accel: m/s^2, cap on the turn's centripetal acceleration v |w| (the speed gives way).
        compensate: whether stance torques cancel the joints' modelled damping and friction.
        max_reach: m, largest horizontal distance of a foot target from its hip.
        swing_kp, swing_kd: N/m, N s/m, the swing foot's Cartesian PD.
        kp_pos, kd_pos: (3,) 1/s^2, 1/s, trunk position and velocity gains (x, y, z).
        kp_rot, kd_rot: (3,) 1/s^2, 1/s, trunk attitude gains (roll, pitch, yaw).
    """

    period: float = 0.3
    height: float = STAND_HEIGHT
    swing_height: float = 0.08
    mu: float = 0.4
    v_max: float = 2.0
    v_min: float = 0.0
    w_max: float = 2.0
    accel: float = 2.0
    yaw_accel: float = 6.0
    raibert_gain: float = 0.1
    turn_gain: float = 0.02
    lateral_accel: float = 2.0
    compensate: bool = True
    max_reach: float = 0.22
    swing_kp: float = 700.0
    swing_kd: float = 15.0
    kp_pos: tuple[float, float, float] = (20.0, 20.0, 120.0)
    kd_pos: tuple[float, float, float] = (8.0, 8.0, 20.0)
    kp_rot: tuple[float, float, float] = (250.0, 250.0, 40.0)
    kd_rot: tuple[float, float, float] = (25.0, 25.0, 12.0)


TROT = GaitSpec()  # the ``go1`` policy
# the ``go1_slow`` policy: a slower step (0.4 s cycle), a smaller box and 0.4x the rate limits, so
# that it answers a command later (rise times about 1.5x the default's, bench/bench_go1_gaits.py)
SLOW_TROT = GaitSpec(period=0.4, v_max=0.8, w_max=1.5, accel=0.8, yaw_accel=2.5)


def tracked_box(gait: GaitSpec) -> ControlBox:
    """The twists the trot tracks everywhere: |w| <= w_max, and v up to v_max and to the speed at which
    a turn at w_max stays within ``lateral_accel`` (2 / 2 = 1 m/s by default, faster only straight;
    ``SLOW_TROT``: v_max, 0.8 m/s)."""
    return ControlBox(
        v=(gait.v_min, min(gait.v_max, gait.lateral_accel / gait.w_max)), w=(-gait.w_max, gait.w_max)
    )


def _nnls(lhs: np.ndarray, rhs: np.ndarray, max_iterations: int = 200) -> list[float]:
    """argmin ||lhs x - rhs|| over x >= 0, lhs (m, n) and rhs (m,) float64, C-contiguous and finite.

    The Lawson-Hanson routine that ``scipy.optimize.nnls`` wraps, called directly: the wrapper's
    input checks cost more than solving these 14 x 8 problems (5 us against 3.5 us, 500 times a
    simulated second); the inputs here are built by the controller from MuJoCo's state.
    """
    x, _, info = lawson_hanson(lhs, rhs, max_iterations)
    if info != 1:
        raise RuntimeError(
            f"the stance-force NNLS did not converge in {max_iterations} iterations (info {info})"
        )
    return x.tolist()


def _clip(x: float, bound: float) -> float:
    """x clipped to [-bound, bound] (bound >= 0)."""
    return min(max(x, -bound), bound)


class Go1Controller:
    """The trot controller on a ``Go1Scene``; call ``step(twist)`` once per control period.

    Attributes:
        max_speed: m/s, the forward speed the trot reaches and holds, straight, on every floor
            and payload of Table V (2.0; the top of the box it clips commands to). In a turn the
            speed is held below ``GaitSpec.lateral_accel`` / |w| (1.0 m/s at 2 rad/s).
        max_yaw_rate: rad/s, the largest |w| (2.0, reached in place and at every speed).
    """

    def __init__(
        self,
        scene: Go1Scene,
        control_period: float = 0.02,
        gait: GaitSpec | None = None,
        sensors: SensorSpec | None = None,
    ):
        if not control_period > 0:
            raise ValueError(f"control_period must be positive, got {control_period} s")
        self.scene = scene
        self.gait = g = GaitSpec() if gait is None else gait
        self.control_period = control_period
        self.dt = float(scene.model.opt.timestep)
        self.substeps = max(1, round(control_period / self.dt))
        # s of stance before a foot is planted (a trot's stance is half a cycle)
        self._planted_after = PLANTED_AFTER * 0.5 * g.period - 1e-9
        self.max_speed = g.v_max
        self.max_yaw_rate = g.w_max
        model, data = scene.model, scene.data
        self._trunk = scene.robot_body
        # nominal mass and composite inertia: the controller's model excludes the payload
        base = model.body_mass[self._trunk] - scene.spec.payload
        self._mass = float(model.body_subtreemass[self._trunk] - model.body_mass[self._trunk] + base)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        inertia = full[3:6, 3:6] * (self._mass / float(model.body_subtreemass[self._trunk]))
        self._inertia_body = inertia.tolist()  # (3, 3) about the trunk origin in the trunk frame, kg m^2
        # views into MjData's buffers (which never move), read once per physics step
        self._bias = data.qfrc_bias
        self._model, self._data = model, data
        self._sites = scene.foot_sites.tolist()
        # rows 3i to 3i + 2: foot i's translational Jacobian; rows 12 + 3i to 14 + 3i its rotational
        # one, which only the state estimate reads (its feet roll)
        jacobians = np.zeros((24, model.nv))
        self._jacobian = jacobians[:12]
        # what the controller knows of the trunk: the truth, or the IMU and leg-kinematics estimate
        self.state = (
            TrueState(scene, self._jacobian)
            if sensors is None
            else EstimatedState(scene, jacobians, sensors, self.dt)
        )
        self._jacobian_rows = [
            (jacobians[3 * i : 3 * i + 3], jacobians[12 + 3 * i : 15 + 3 * i] if sensors else None, site)
            for i, site in enumerate(self._sites)
        ]
        # (12, 12) the feet's Jacobian on the leg joints; block diagonal (a foot moves with its own
        # leg's joints only), so that tau = J_legs^T f maps every leg's foot force at once
        self._leg_jacobian = self._jacobian[:, 6:18]
        self._damping = model.dof_damping[6:18].tolist()
        self._friction = model.dof_frictionloss[6:18].tolist()
        # the NNLS of the stance forces over the friction pyramid's edges (mu, 0, 1), (-mu, 0, 1),
        # (0, mu, 1), (0, -mu, 1), for 2 (trot) or 4 (standing) stance legs: the rows of the net
        # force (weighted) and of the regulariser (keeping forces small) are the same every step
        mu = g.mu
        edges = np.array([[mu, 0.0, 1.0], [-mu, 0.0, 1.0], [0.0, mu, 1.0], [0.0, -mu, 1.0]]).T
        # square roots of the wrench weights (force N, torque N m)
        self._weights = np.sqrt(np.array([1.0, 1.0, 1.0, 20.0, 20.0, 10.0])).tolist()
        self._problems = {}
        for n in (2, 4):
            lhs = np.zeros((6 + 4 * n, 4 * n))
            lhs[:3] = np.tile(edges, n) * np.array(self._weights[:3])[:, None]
            lhs[6:] = 1e-2 * np.eye(4 * n)
            self._problems[n] = (lhs, np.zeros(6 + 4 * n))
        self._kp_pos, self._kd_pos = tuple(map(float, g.kp_pos)), tuple(map(float, g.kd_pos))
        self._kp_rot, self._kd_rot = tuple(map(float, g.kp_rot)), tuple(map(float, g.kd_rot))
        self.reset()

    def reset(self) -> None:
        """Restarts the gait standing, with the current pose as the reference."""
        self._v, self._w = 0.0, 0.0  # the shaped command
        self._target_v, self._target_w = 0.0, 0.0
        self._phase = 0.0
        self._standing = True
        # s each leg has been in stance (standing at rest: all four planted), and the legs whose feet
        # the state estimate may take to stand still
        self._stance_age = [self._planted_after] * 4
        self._planted = ALL_LEGS
        self.state.reset()
        self._ref_x, self._ref_y, self._ref_yaw = self.state.pose.tolist()
        self._liftoff = [[0.0, 0.0, 0.0] for _ in range(4)]  # each foot's, set as its swing starts
        self._swinging = [False] * 4

    @property
    def command(self) -> np.ndarray:
        """(2,) the shaped (rate-limited) twist (v m/s, w rad/s) the trunk is tracking now."""
        return np.array([self._v, self._w])

    @property
    def pose_estimate(self) -> np.ndarray | None:
        """(3,) the planar pose (x m, y m, yaw rad) the robot estimates from its IMU and legs; None
        when the controller reads the simulator's true state."""
        return self.state.pose if self.state.estimated else None

    @property
    def standing(self) -> bool:
        """Whether the robot stands on all four feet (the gait is paused)."""
        return self._standing

    # -- the public step ---------------------------------------------------------------------------

    def step(self, twist: np.ndarray) -> None:
        """Follows ``twist`` (v m/s, w rad/s) for one control period of physics steps.

        The twist is clipped to [v_min, v_max] x [-w_max, w_max]; contacts are fresh afterwards.
        """
        twist = np.asarray(twist, dtype=float).reshape(2)
        if not np.all(np.isfinite(twist)):
            raise ValueError(f"twist must be finite, got {twist}")
        g = self.gait
        v, w = min(max(float(twist[0]), g.v_min), g.v_max), _clip(float(twist[1]), g.w_max)
        # the turn's centripetal acceleration v |w| is capped by slowing down, never by turning less
        if abs(v * w) > g.lateral_accel:
            v = g.lateral_accel / abs(w)
        self._target_v, self._target_w = v, w
        model, data, apply_torques = self.scene.model, self.scene.data, self.scene.apply_torques
        for _ in range(self.substeps):
            mujoco.mj_step1(model, data)
            apply_torques(self._torques())
            mujoco.mj_step2(model, data)
        mujoco.mj_forward(model, data)

    # -- one physics step of control ---------------------------------------------------------------

    def _shape_command(self, rot: list[float], vx: float, vy: float) -> None:
        """Rate-limits the command towards the target; rot (9,) the trunk's rotation, row-major."""
        g, dt = self.gait, self.dt
        v = self._v + _clip(self._target_v - self._v, g.accel * dt)
        w = self._w + _clip(self._target_w - self._w, g.yaw_accel * dt)
        # while the speed ramps down, the turn may only tighten as far as the lateral cap allows
        speed = max(v, vx * rot[0] + vy * rot[3])
        if abs(speed * w) > g.lateral_accel:
            w = _clip(w, g.lateral_accel / speed)
        self._v, self._w = v, w

    def _advance_gait(self, state: TrunkState, speed: float, yaw_rate: float) -> tuple[int, ...]:
        """Moves the gait clock one step; returns the legs in stance (indices into ``LEGS``)."""
        idle = abs(self._target_v) < 0.02 and abs(self._target_w) < 0.05 and self._v == 0.0 and self._w == 0.0
        if self._standing:
            if idle:
                return ALL_LEGS
            self._standing, self._phase = False, 0.0
        else:
            before = self._phase
            self._phase = (self._phase + self.dt / self.gait.period) % 1.0
            touchdown = (before < 0.5 <= self._phase) or self._phase < before
            if touchdown and idle and speed < 0.15 and abs(yaw_rate) < 0.3:
                # stand where the robot is: pulling back to the integrated reference would walk it
                self._standing, self._phase = True, 0.0
                self._ref_x, self._ref_y, self._ref_yaw = state.pos[0], state.pos[1], state.yaw
                return ALL_LEGS
        return PAIR_B if self._phase < 0.5 else PAIR_A

    def _torques(self) -> list[float]:
        """(12,) joint torques (N m) for the current state; advances the gait clock by one step."""
        for rows, rotational, site in self._jacobian_rows:
            mujoco.mj_jacSite(self._model, self._data, rows, rotational, site)
        state = self.state.read(self._planted)
        rot, vel, omega, pos = state.rot, state.vel, state.omega, state.pos
        self._shape_command(rot, vel[0], vel[1])
        yaw = math.atan2(rot[3], rot[0])
        v_cmd, w_cmd = self._v, self._w
        vel_cmd = (v_cmd * math.cos(yaw), v_cmd * math.sin(yaw), 0.0)
        yaw_rate = rot[6] * omega[0] + rot[7] * omega[1] + rot[8] * omega[2]
        stance = self._advance_gait(state, math.hypot(vel[0], vel[1]), yaw_rate)
        # the feet the state estimate may take to stand still next step: past the touchdown's slip
        # (the first 30 % of a stance, where the feet still move at 0.1-0.9 m/s), also at a stop
        ages, dt = self._stance_age, self.dt
        for i in ALL_LEGS:
            ages[i] = ages[i] + dt if i in stance else 0.0
        self._planted = tuple(i for i in stance if ages[i] >= self._planted_after)
        force, torque = self._wrench(rot, yaw, pos, vel, omega, vel_cmd, w_cmd)
        feet = state.feet
        # (12,) N, the force each leg is to exert at its foot, (x, y, z) per leg in the state's frame
        foot_forces = [0.0] * 12
        self._stance_forces(foot_forces, stance, feet, state.com, force, torque)
        self._swing_forces(foot_forces, stance, feet, state.foot_velocities, rot, pos, vel, vel_cmd, w_cmd)
        if self.state.estimated:  # into MuJoCo's world frame, where the Jacobians are
            m = state.to_world
            for i in range(4):
                fx, fy, fz = foot_forces[3 * i : 3 * i + 3]
                foot_forces[3 * i : 3 * i + 3] = (
                    m[0] * fx + m[1] * fy + m[2] * fz,
                    m[3] * fx + m[4] * fy + m[5] * fz,
                    m[6] * fx + m[7] * fy + m[8] * fz,
                )
        tau = (np.array(foot_forces) @ self._leg_jacobian).tolist()
        if self.gait.compensate:  # the stance joints' viscous and dry friction, known from the model
            damping, friction, qvel = self._damping, self._friction, state.joint_velocities
            for i in stance:
                for j in range(3 * i, 3 * i + 3):
                    qd = qvel[j]
                    tau[j] += damping[j] * qd + friction[j] * math.tanh(qd / 0.05)
        if len(stance) < 4:  # gravity and Coriolis of the swing legs
            bias = self._bias[6:18].tolist()
            for i in PAIR_A if stance is PAIR_B else PAIR_B:
                for j in range(3 * i, 3 * i + 3):
                    tau[j] += bias[j]
        return tau

    def _wrench(
        self,
        rot: list[float],
        yaw: float,
        pos: list[float],
        vel: list[float],
        omega: list[float],
        vel_cmd: tuple[float, float, float],
        w_cmd: float,
    ) -> tuple[list[float], list[float]]:
        """The desired net force (3,) N and torque (3,) N m on the trunk in the state's frame (the
        world's as the robot knows it); ``rot`` (9,) the trunk's rotation (row-major), ``omega`` (3,)
        its angular velocity in the trunk frame."""
        g, dt = self.gait, self.dt
        # references integrated from the shaped command, kept within reach of the trunk
        self._ref_x += vel_cmd[0] * dt
        self._ref_y += vel_cmd[1] * dt
        ex, ey = self._ref_x - pos[0], self._ref_y - pos[1]
        distance = math.hypot(ex, ey)
        if distance > 0.1:
            ex, ey = ex * (0.1 / distance), ey * (0.1 / distance)
            self._ref_x, self._ref_y = pos[0] + ex, pos[1] + ey
        self._ref_yaw = wrap_angle(self._ref_yaw + w_cmd * dt)
        yaw_error = _clip(wrap_angle(self._ref_yaw - yaw), 0.2)
        self._ref_yaw = wrap_angle(yaw + yaw_error)
        # plus the centripetal acceleration of the commanded arc, w x v, as a feedforward
        kp, kd, m = self._kp_pos, self._kd_pos, self._mass
        force = [
            m * (kp[0] * ex + kd[0] * (vel_cmd[0] - vel[0]) - w_cmd * vel_cmd[1]),
            m * (kp[1] * ey + kd[1] * (vel_cmd[1] - vel[1]) + w_cmd * vel_cmd[0]),
            m * (kp[2] * (g.height - pos[2]) + kd[2] * (vel_cmd[2] - vel[2]) + GRAVITY),
        ]
        # attitude error: the rotation vector from the trunk to the level frame of the reference yaw,
        # the skew part of Rz(yaw + yaw_error) rot^T, in the state's frame
        c, s = math.cos(yaw + yaw_error), math.sin(yaw + yaw_error)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        ax = 0.5 * (r12 - (s * r20 + c * r21))
        ay = 0.5 * ((c * r20 - s * r21) - r02)
        az = 0.5 * ((s * r00 + c * r01) - (c * r10 - s * r11))
        kp, kd = self._kp_rot, self._kd_rot
        alpha = (
            kp[0] * (r00 * ax + r10 * ay + r20 * az) + kd[0] * (r20 * w_cmd - omega[0]),
            kp[1] * (r01 * ax + r11 * ay + r21 * az) + kd[1] * (r21 * w_cmd - omega[1]),
            kp[2] * (r02 * ax + r12 * ay + r22 * az) + kd[2] * (r22 * w_cmd - omega[2]),
        )
        i0, i1, i2 = (row[0] * alpha[0] + row[1] * alpha[1] + row[2] * alpha[2] for row in self._inertia_body)
        torque = [
            r00 * i0 + r01 * i1 + r02 * i2,
            r10 * i0 + r11 * i1 + r12 * i2,
            r20 * i0 + r21 * i1 + r22 * i2,
        ]
        return force, torque

    def _stance_forces(
        self,
        foot_forces: list[float],
        stance: tuple[int, ...],
        feet: list[list[float]],
        com: list[float],
        force: list[float],
        torque: list[float],
    ) -> None:
        """Writes the stance feet's forces into ``foot_forces`` (12,): minus the ground reaction forces
        of the friction-pyramid NNLS (so that tau = -J^T f)."""
        lhs, rhs = self._problems[len(stance)]
        mu, (w0, w1, w2, w3, w4, w5) = self.gait.mu, self._weights
        cx, cy, cz = com
        # the torque rows: (foot - com) x edge for each stance foot's four edges, weighted
        row_x, row_y, row_z = [], [], []
        for i in stance:
            a, b, c = feet[i][0] - cx, feet[i][1] - cy, feet[i][2] - cz
            row_x += (w3 * b, w3 * b, w3 * (b - c * mu), w3 * (b + c * mu))
            row_y += (w4 * (c * mu - a), w4 * (-c * mu - a), w4 * -a, w4 * -a)
            row_z += (w5 * -(b * mu), w5 * (b * mu), w5 * (a * mu), w5 * -(a * mu))
        lhs[3:6] = (row_x, row_y, row_z)
        rhs[:6] = (
            w0 * force[0],
            w1 * force[1],
            w2 * force[2],
            w3 * torque[0],
            w4 * torque[1],
            w5 * torque[2],
        )
        beta = _nnls(lhs, rhs)
        for k, i in enumerate(stance):
            b0, b1, b2, b3 = beta[4 * k : 4 * k + 4]
            foot_forces[3 * i : 3 * i + 3] = (
                -(mu * b0 - mu * b1),
                -(mu * b2 - mu * b3),
                -(b0 + b1 + b2 + b3),
            )

    def _swing_forces(
        self,
        foot_forces: list[float],
        stance: tuple[int, ...],
        feet: list[list[float]],
        foot_velocities: list[float],
        rot: list[float],
        pos: list[float],
        vel: list[float],
        vel_cmd: tuple[float, float, float],
        w_cmd: float,
    ) -> None:
        """Writes the swing feet's forces into ``foot_forces`` (12,): Raibert targets, a Cartesian PD."""
        for i in stance:
            self._swinging[i] = False
        if len(stance) == 4:
            return
        g = self.gait
        swing_time, kp, kd = 0.5 * g.period, g.swing_kp, g.swing_kd
        for i in PAIR_A if stance is PAIR_B else PAIR_B:
            leg_phase = (self._phase if i in PAIR_A else self._phase - 0.5) / 0.5  # in [0, 1)
            foot = feet[i]
            if not self._swinging[i]:
                self._swinging[i] = True
                self._liftoff[i] = foot
            # the hip's position and velocity at touchdown, the trunk moving on the commanded twist
            remaining = (1.0 - leg_phase) * swing_time
            hx, hy = HIP_OFFSETS[i]
            ox, oy = rot[0] * hx + rot[1] * hy, rot[3] * hx + rot[4] * hy
            c, s = math.cos(w_cmd * remaining), math.sin(w_cmd * remaining)
            ox, oy = c * ox - s * oy, s * ox + c * oy
            hip_x, hip_y = pos[0] + vel_cmd[0] * remaining + ox, pos[1] + vel_cmd[1] * remaining + oy
            # Raibert: the neutral point, velocity feedback and a shift out of the turn (v x w)
            tx = hip_x + (vel_cmd[0] - w_cmd * oy) * (swing_time / 2) + g.raibert_gain * (vel[0] - vel_cmd[0])
            ty = hip_y + (vel_cmd[1] + w_cmd * ox) * (swing_time / 2) + g.raibert_gain * (vel[1] - vel_cmd[1])
            tx, ty = tx + g.turn_gain * vel[1] * w_cmd, ty - g.turn_gain * vel[0] * w_cmd
            reach_x, reach_y = tx - hip_x, ty - hip_y
            norm = math.hypot(reach_x, reach_y)
            if norm > g.max_reach:
                tx, ty = hip_x + reach_x * (g.max_reach / norm), hip_y + reach_y * (g.max_reach / norm)
            # smoothstep from the liftoff point to the target on the ground, a raised cosine of
            # swing_height on top
            s = leg_phase * leg_phase * (3.0 - 2.0 * leg_phase)
            ds = 6.0 * leg_phase * (1.0 - leg_phase) / swing_time
            x0, y0, z0 = self._liftoff[i]
            dx, dy, dz = tx - x0, ty - y0, FOOT_RADIUS - z0
            angle = 2.0 * math.pi * leg_phase
            lift = 0.5 * g.swing_height * (1.0 - math.cos(angle))
            lift_vel = g.swing_height * math.pi * math.sin(angle) / swing_time
            vx, vy, vz = foot_velocities[3 * i : 3 * i + 3]
            cart_x = kp * (x0 + dx * s - foot[0]) + kd * (dx * ds - vx)
            cart_y = kp * (y0 + dy * s - foot[1]) + kd * (dy * ds - vy)
            cart_z = kp * (z0 + dz * s + lift - foot[2]) + kd * (dz * ds + lift_vel - vz)
            foot_forces[3 * i : 3 * i + 3] = (cart_x, cart_y, cart_z)
