"""A model-based trot for the Go1 that tracks a twist (v, w) (issue 15; the analogue of Unitree's MPC).

Everything runs at the physics rate (500 Hz at the default 2 ms step) in numpy:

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
   by ``scipy.optimize.nnls``, mapped to joint torques by tau = -J^T f.
5. Swing legs: Raibert foot placement with velocity feedback, x_td = hip_td + v T_st / 2 +
   k (v - v_cmd) + centripetal term, on a smooth lift-and-place trajectory tracked by a Cartesian
   PD through J^T plus gravity and Coriolis compensation of the leg.

The state is the simulator's truth (a real Go1 would estimate it from the IMU and leg kinematics).
Torques pass through ``Go1Scene.apply_torques``: the motors' torque limits and a DC-motor
torque-speed line up to the joints' rated speeds.

Measured (``bench/bench_go1.py``, +1 kg, mu 0.5 and 1.5; steady state after 2 s): straight, the
trot holds every v in [0, 2] m/s within 0.01 m/s; in place, every |w| <= 2 rad/s; while walking,
(v, w) is tracked within about 0.05 where v |w| <= 2 m/s^2, and beyond that the speed gives way
(v = 2 / |w|: 1.0 m/s at 2 rad/s, 1.3 m/s at 1.5 rad/s). The rectangle tracked everywhere is
v in [0, 1] m/s x |w| <= 2 rad/s. Transients follow the rate limits (2 m/s^2, 6 rad/s^2), and the
trot itself makes the yaw rate wobble by about +-0.15 rad/s at the step frequency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import nnls

from ocr_vn.spec import ControlBox
from ocr_vn.utils import wrap_angle
from sim.robots.go1.model import FOOT_RADIUS, STAND_HEIGHT, Go1Scene

GRAVITY = 9.81
HIP_OFFSETS = np.array(  # (4, 3) m, nominal foot positions under the hips in the trunk frame
    [[0.1881, -0.12675, 0.0], [0.1881, 0.12675, 0.0], [-0.1881, -0.12675, 0.0], [-0.1881, 0.12675, 0.0]]
)
PAIR_A = np.array([True, False, False, True])  # FR and RL swing in the first half of the cycle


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


def tracked_box(gait: GaitSpec) -> ControlBox:
    """The twists the trot tracks everywhere: |w| <= w_max, and v up to the speed at which a turn at
    w_max stays within ``lateral_accel`` (2 / 2 = 1 m/s by default); faster only straight."""
    return ControlBox(
        v=(gait.v_min, min(gait.v_max, gait.lateral_accel / gait.w_max)), w=(-gait.w_max, gait.w_max)
    )


def _skew(r: np.ndarray) -> np.ndarray:
    """(3, 3) the cross-product matrix of r (3,)."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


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
        command: (2,) the shaped (rate-limited) twist the trunk is tracking now.
    """

    def __init__(self, scene: Go1Scene, control_period: float = 0.02, gait: GaitSpec | None = None):
        if not control_period > 0:
            raise ValueError(f"control_period must be positive, got {control_period} s")
        self.scene = scene
        self.gait = GaitSpec() if gait is None else gait
        self.control_period = control_period
        self.dt = float(scene.model.opt.timestep)
        self.substeps = max(1, round(control_period / self.dt))
        self.max_speed = self.gait.v_max
        self.max_yaw_rate = self.gait.w_max
        model, data = scene.model, scene.data
        self._trunk = scene.robot_body
        # nominal mass and composite inertia: the controller's model excludes the payload
        base = model.body_mass[self._trunk] - scene.spec.payload
        self._mass = float(model.body_subtreemass[self._trunk] - model.body_mass[self._trunk] + base)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        inertia = full[3:6, 3:6] * (self._mass / float(model.body_subtreemass[self._trunk]))
        self._inertia_body = inertia  # (3, 3) about the trunk origin in the trunk frame, kg m^2
        self._dofs = [np.arange(6 + 3 * i, 9 + 3 * i) for i in range(4)]
        self._jacp = np.zeros((3, model.nv))
        self._damping = [model.dof_damping[d] for d in self._dofs]
        self._friction = [model.dof_frictionloss[d] for d in self._dofs]
        mu = self.gait.mu
        edges = np.array([[mu, 0.0, 1.0], [-mu, 0.0, 1.0], [0.0, mu, 1.0], [0.0, -mu, 1.0]]).T
        self._edges = edges  # (3, 4) generators of the friction pyramid
        # square roots of the wrench weights (force N, torque N m); the regulariser keeps forces small
        self._weights = np.sqrt(np.array([1.0, 1.0, 1.0, 20.0, 20.0, 10.0]))
        self._regularisation = 1e-2
        self._kp_pos, self._kd_pos = np.asarray(self.gait.kp_pos), np.asarray(self.gait.kd_pos)
        self._kp_rot, self._kd_rot = np.asarray(self.gait.kp_rot), np.asarray(self.gait.kd_rot)
        self.reset()

    def reset(self) -> None:
        """Restarts the gait standing, with the current pose as the reference."""
        data = self.scene.data
        self.command = np.zeros(2)
        self._target = np.zeros(2)
        self._phase = 0.0
        self._standing = True
        self._ref_xy = data.qpos[:2].copy()
        self._ref_yaw = self.scene.pose[2]
        self._liftoff = data.site_xpos[self.scene.foot_sites].copy()
        self._swinging = np.zeros(4, dtype=bool)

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
        v, w = np.clip(twist[0], g.v_min, g.v_max), np.clip(twist[1], -g.w_max, g.w_max)
        # the turn's centripetal acceleration v |w| is capped by slowing down, never by turning less
        if abs(v * w) > g.lateral_accel:
            v = g.lateral_accel / abs(w)
        self._target = np.array([v, w])
        model, data = self.scene.model, self.scene.data
        for _ in range(self.substeps):
            mujoco.mj_step1(model, data)
            self.scene.apply_torques(self._torques())
            mujoco.mj_step2(model, data)
        mujoco.mj_forward(model, data)

    # -- one physics step of control ---------------------------------------------------------------

    def _shape_command(self) -> None:
        g, dt = self.gait, self.dt
        v, w = float(self.command[0]), float(self.command[1])
        v += _clip(float(self._target[0]) - v, g.accel * dt)
        w += _clip(float(self._target[1]) - w, g.yaw_accel * dt)
        # while the speed ramps down, the turn may only tighten as far as the lateral cap allows
        heading = self.scene.data.xmat[self._trunk]
        speed = max(v, float(self.scene.data.qvel[0] * heading[0] + self.scene.data.qvel[1] * heading[3]))
        if abs(speed * w) > g.lateral_accel:
            w = _clip(w, g.lateral_accel / speed)
        self.command = np.array([v, w])

    def _advance_gait(self, speed: float, yaw_rate: float) -> np.ndarray:
        """Moves the gait clock one step; returns (4,) bool, the legs in stance."""
        g = self.gait
        idle = abs(self._target[0]) < 0.02 and abs(self._target[1]) < 0.05 and not self.command.any()
        if self._standing:
            if idle:
                return np.ones(4, dtype=bool)
            self._standing, self._phase = False, 0.0
        else:
            before = self._phase
            self._phase = (self._phase + self.dt / g.period) % 1.0
            touchdown = (before < 0.5 <= self._phase) or self._phase < before
            if touchdown and idle and speed < 0.15 and abs(yaw_rate) < 0.3:
                # stand where the robot is: pulling back to the integrated reference would walk it
                self._standing, self._phase = True, 0.0
                self._ref_xy = self.scene.data.qpos[:2].copy()
                self._ref_yaw = self.scene.pose[2]
                return np.ones(4, dtype=bool)
        swing_a = self._phase < 0.5
        return ~PAIR_A if swing_a else PAIR_A.copy()

    def _torques(self) -> np.ndarray:
        """(12,) joint torques (N m) for the current state; advances the gait clock by one step."""
        data = self.scene.data
        self._shape_command()
        rot = data.xmat[self._trunk].reshape(3, 3)
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        pos, vel = data.qpos[:3], data.qvel[:3]
        v_cmd, w_cmd = float(self.command[0]), float(self.command[1])
        vel_cmd = np.array([v_cmd * math.cos(yaw), v_cmd * math.sin(yaw), 0.0])
        yaw_rate = float(rot[2] @ data.qvel[3:6])
        stance = self._advance_gait(math.hypot(vel[0], vel[1]), yaw_rate)
        force, torque = self._wrench(rot, yaw, pos, vel, vel_cmd, w_cmd)
        feet = data.site_xpos[self.scene.foot_sites]
        jacobians = np.empty((4, 3, self.scene.model.nv))
        for i in range(4):
            mujoco.mj_jacSite(self.scene.model, data, jacobians[i], None, int(self.scene.foot_sites[i]))
        tau = np.zeros(12)
        self._stance_torques(tau, stance, feet, jacobians, force, torque)
        self._swing_torques(tau, stance, feet, jacobians, rot, pos, vel, vel_cmd, w_cmd)
        return tau

    def _wrench(
        self, rot: np.ndarray, yaw: float, pos: np.ndarray, vel: np.ndarray, vel_cmd: np.ndarray, w_cmd: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The desired net force (3,) N and torque (3,) N m on the trunk, world frame."""
        g, dt = self.gait, self.dt
        # references integrated from the shaped command, kept within reach of the trunk
        self._ref_xy += vel_cmd[:2] * dt
        error_xy = self._ref_xy - pos[:2]
        distance = math.hypot(error_xy[0], error_xy[1])
        if distance > 0.1:
            error_xy *= 0.1 / distance
            self._ref_xy = pos[:2] + error_xy
        self._ref_yaw = wrap_angle(self._ref_yaw + w_cmd * dt)
        yaw_error = _clip(wrap_angle(self._ref_yaw - yaw), 0.2)
        self._ref_yaw = wrap_angle(yaw + yaw_error)
        pos_error = np.array([error_xy[0], error_xy[1], g.height - pos[2]])
        # plus the centripetal acceleration of the commanded arc, w x v, as a feedforward
        accel = self._kp_pos * pos_error + self._kd_pos * (vel_cmd - vel)
        accel += (-w_cmd * vel_cmd[1], w_cmd * vel_cmd[0], GRAVITY)
        # attitude error: the rotation vector from the trunk to the level frame of the reference yaw
        c, s = math.cos(yaw + yaw_error), math.sin(yaw + yaw_error)
        error = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ rot.T
        axis = 0.5 * np.array(
            [error[2, 1] - error[1, 2], error[0, 2] - error[2, 0], error[1, 0] - error[0, 1]]
        )
        omega_body = self.scene.data.qvel[3:6]
        alpha = self._kp_rot * (rot.T @ axis) + self._kd_rot * (rot[2] * w_cmd - omega_body)
        return self._mass * accel, rot @ (self._inertia_body @ alpha)

    def _stance_torques(
        self,
        tau: np.ndarray,
        stance: np.ndarray,
        feet: np.ndarray,
        jacobians: np.ndarray,
        force: np.ndarray,
        torque: np.ndarray,
    ) -> None:
        """Writes the stance legs' torques into ``tau`` (12,): friction-pyramid NNLS, tau = -J^T f."""
        data = self.scene.data
        legs = np.flatnonzero(stance)
        n = len(legs)
        com = data.subtree_com[self._trunk]
        lhs = np.zeros((6 + 4 * n, 4 * n))
        for k, i in enumerate(legs):
            lhs[:3, 4 * k : 4 * k + 4] = self._edges
            lhs[3:6, 4 * k : 4 * k + 4] = _skew(feet[i] - com) @ self._edges
        lhs[:6] *= self._weights[:, None]
        lhs[6:] = self._regularisation * np.eye(4 * n)
        rhs = np.zeros(6 + 4 * n)
        rhs[:3], rhs[3:6] = force, torque
        rhs[:6] *= self._weights
        beta = nnls(lhs, rhs, maxiter=200)[0]
        for k, i in enumerate(legs):
            dofs = self._dofs[i]
            grf = self._edges @ beta[4 * k : 4 * k + 4]
            tau[dofs - 6] = -jacobians[i][:, dofs].T @ grf
            if self.gait.compensate:  # the joints' viscous and dry friction, known from the model
                qd = data.qvel[dofs]
                tau[dofs - 6] += self._damping[i] * qd + self._friction[i] * np.tanh(qd / 0.05)

    def _swing_torques(
        self,
        tau: np.ndarray,
        stance: np.ndarray,
        feet: np.ndarray,
        jacobians: np.ndarray,
        rot: np.ndarray,
        pos: np.ndarray,
        vel: np.ndarray,
        vel_cmd: np.ndarray,
        w_cmd: float,
    ) -> None:
        """Writes the swing legs' torques into ``tau`` (12,): Raibert targets, Cartesian PD through J^T."""
        data, g = self.scene.data, self.gait
        swing_time = 0.5 * g.period
        for i in np.flatnonzero(~stance):
            leg_phase = (self._phase if PAIR_A[i] else self._phase - 0.5) / 0.5  # in [0, 1)
            if not self._swinging[i]:
                self._swinging[i] = True
                self._liftoff[i] = feet[i]
            # the hip's position and velocity at touchdown, the trunk moving on the commanded twist
            remaining = (1.0 - leg_phase) * swing_time
            offset = rot @ HIP_OFFSETS[i]
            c, s = math.cos(w_cmd * remaining), math.sin(w_cmd * remaining)
            offset_td = np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], 0.0])
            hip_td = pos + vel_cmd * remaining + offset_td
            hip_vel = vel_cmd + (-w_cmd * offset_td[1], w_cmd * offset_td[0], 0.0)
            # Raibert: the neutral point, velocity feedback and a shift out of the turn (v x w)
            target = hip_td + hip_vel * (swing_time / 2) + g.raibert_gain * (vel - vel_cmd)
            target += (g.turn_gain * vel[1] * w_cmd, -g.turn_gain * vel[0] * w_cmd, 0.0)
            reach = target[:2] - hip_td[:2]
            norm = math.hypot(reach[0], reach[1])
            if norm > g.max_reach:
                target[:2] = hip_td[:2] + reach * (g.max_reach / norm)
            target[2] = FOOT_RADIUS
            # smoothstep along the ground, a raised cosine of swing_height on top
            s = leg_phase * leg_phase * (3.0 - 2.0 * leg_phase)
            ds = 6.0 * leg_phase * (1.0 - leg_phase) / swing_time
            start = self._liftoff[i]
            desired = start + (target - start) * s
            desired_vel = (target - start) * ds
            desired[2] += 0.5 * g.swing_height * (1.0 - math.cos(2.0 * math.pi * leg_phase))
            desired_vel[2] += g.swing_height * math.pi * math.sin(2.0 * math.pi * leg_phase) / swing_time
            cart = g.swing_kp * (desired - feet[i]) + g.swing_kd * (desired_vel - jacobians[i] @ data.qvel)
            dofs = self._dofs[i]
            tau[dofs - 6] = jacobians[i][:, dofs].T @ cart + data.qfrc_bias[dofs]
        self._swinging &= ~stance
