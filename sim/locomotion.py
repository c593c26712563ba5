"""A model-based trot for the Go1 that tracks a twist (v, w) (issue 15; the analogue of Unitree's MPC).

Everything runs at the physics rate (500 Hz at the default 2 ms step) in numpy:

1. Command shaping: the twist is clipped to the reachable box and rate-limited (``GaitSpec.accel``,
   ``GaitSpec.yaw_accel``); the shaped command is what the trunk is asked to do.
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
Torques are clipped to the motors' limits by the actuators' control ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import nnls

from sim.go1 import FOOT_RADIUS, Go1Scene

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
        swing_kp, swing_kd: N/m, N s/m, the swing foot's Cartesian PD.
        kp_pos, kd_pos: (3,) 1/s^2, 1/s, trunk position and velocity gains (x, y, z).
        kp_rot, kd_rot: (3,) 1/s^2, 1/s, trunk attitude gains (roll, pitch, yaw).
    """

    period: float = 0.3
    height: float = 0.28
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
    swing_kp: float = 700.0
    swing_kd: float = 15.0
    kp_pos: tuple[float, float, float] = (20.0, 20.0, 120.0)
    kd_pos: tuple[float, float, float] = (8.0, 8.0, 20.0)
    kp_rot: tuple[float, float, float] = (250.0, 250.0, 40.0)
    kd_rot: tuple[float, float, float] = (25.0, 25.0, 12.0)


def _skew(r: np.ndarray) -> np.ndarray:
    """(3, 3) the cross-product matrix of r (3,)."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


class Go1Controller:
    """The trot controller on a ``Go1Scene``; call ``step(twist)`` once per control period.

    Attributes:
        max_speed: m/s, the forward speed the trot reaches and holds on every floor and payload of
            the benchmark (the top of the box it clips commands to).
        max_yaw_rate: rad/s, likewise for |w|.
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
        self._weights = np.sqrt(np.array([1.0, 1.0, 1.0, 20.0, 20.0, 10.0]))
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
        dv = np.clip(self._target[0] - self.command[0], -g.accel * dt, g.accel * dt)
        dw = np.clip(self._target[1] - self.command[1], -g.yaw_accel * dt, g.yaw_accel * dt)
        v, w = self.command[0] + dv, self.command[1] + dw
        # while the speed ramps down, the turn may only tighten as far as the lateral cap allows
        speed = max(v, float(self.scene.data.qvel[:2] @ self.scene.data.xmat[self._trunk, [0, 3]]))
        if abs(speed * w) > g.lateral_accel:
            w = float(np.clip(w, -g.lateral_accel / speed, g.lateral_accel / speed))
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
        scene, data, g = self.scene, self.scene.data, self.gait
        self._shape_command()
        rot = data.xmat[self._trunk].reshape(3, 3)
        yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        pos = data.qpos[:3]
        vel = data.qvel[:3]
        omega = rot @ data.qvel[3:6]
        v_cmd, w_cmd = self.command
        heading = np.array([np.cos(yaw), np.sin(yaw)])
        vel_cmd = np.array([v_cmd * heading[0], v_cmd * heading[1], 0.0])
        stance = self._advance_gait(float(np.hypot(vel[0], vel[1])), float(omega[2]))

        # references integrated from the shaped command, kept near the trunk
        self._ref_xy += vel_cmd[:2] * self.dt
        error_xy = self._ref_xy - pos[:2]
        if np.hypot(*error_xy) > 0.1:
            self._ref_xy = pos[:2] + error_xy * (0.1 / np.hypot(*error_xy))
        self._ref_yaw = _wrap(self._ref_yaw + w_cmd * self.dt)
        yaw_error = _wrap(self._ref_yaw - yaw)
        if abs(yaw_error) > 0.2:
            self._ref_yaw, yaw_error = _wrap(yaw + np.sign(yaw_error) * 0.2), float(np.sign(yaw_error) * 0.2)

        # desired centroidal wrench (world frame)
        kp, kd = np.asarray(g.kp_pos), np.asarray(g.kd_pos)
        pos_error = np.array([self._ref_xy[0] - pos[0], self._ref_xy[1] - pos[1], g.height - pos[2]])
        # the centripetal acceleration of the commanded arc, w x v, as a feedforward
        accel = (
            kp * pos_error + kd * (vel_cmd - vel) + np.array([-w_cmd * vel_cmd[1], w_cmd * vel_cmd[0], 0.0])
        )
        force = self._mass * (accel + np.array([0.0, 0.0, GRAVITY]))
        # attitude error: rotation from the trunk to the level, yaw-referenced frame
        rot_error = _rot_z(yaw + yaw_error) @ rot.T
        axis = 0.5 * np.array(
            [
                rot_error[2, 1] - rot_error[1, 2],
                rot_error[0, 2] - rot_error[2, 0],
                rot_error[1, 0] - rot_error[0, 1],
            ]
        )
        axis_body = rot.T @ axis
        omega_body = data.qvel[3:6]
        omega_cmd_body = rot.T @ np.array([0.0, 0.0, w_cmd])
        alpha_body = np.asarray(g.kp_rot) * axis_body + np.asarray(g.kd_rot) * (omega_cmd_body - omega_body)
        torque = rot @ (self._inertia_body @ alpha_body)

        feet = data.site_xpos[scene.foot_sites]
        com = data.subtree_com[self._trunk]
        tau = np.zeros(12)
        jacobians = []
        for i in range(4):
            mujoco.mj_jacSite(scene.model, data, self._jacp, None, int(scene.foot_sites[i]))
            jacobians.append(self._jacp.copy())

        # stance: a friction-pyramid NNLS for the ground reaction forces
        legs = np.flatnonzero(stance)
        n = len(legs)
        wrench_map = np.zeros((6, 4 * n))
        for k, i in enumerate(legs):
            wrench_map[:3, 4 * k : 4 * k + 4] = self._edges
            wrench_map[3:, 4 * k : 4 * k + 4] = _skew(feet[i] - com) @ self._edges
        lhs = np.vstack([self._weights[:, None] * wrench_map, 1e-2 * np.eye(4 * n)])
        rhs = np.concatenate([self._weights * np.concatenate([force, torque]), np.zeros(4 * n)])
        beta = nnls(lhs, rhs, maxiter=200)[0]
        for k, i in enumerate(legs):
            grf = self._edges @ beta[4 * k : 4 * k + 4]
            tau[3 * i : 3 * i + 3] = -jacobians[i][:, self._dofs[i]].T @ grf
            if g.compensate:
                qd = data.qvel[self._dofs[i]]
                tau[3 * i : 3 * i + 3] += self._damping[i] * qd + self._friction[i] * np.tanh(qd / 0.05)

        # swing: Raibert placement on a lift-and-place trajectory, Cartesian PD through J^T
        swing_time = 0.5 * g.period
        for i in np.flatnonzero(~stance):
            leg_phase = (self._phase if PAIR_A[i] else self._phase - 0.5) / 0.5  # in [0, 1)
            if not self._swinging[i]:
                self._swinging[i] = True
                self._liftoff[i] = feet[i]
            remaining = (1.0 - leg_phase) * swing_time
            offset = rot @ HIP_OFFSETS[i]
            offset_td = _rot_z(w_cmd * remaining) @ offset
            hip_td = pos + vel_cmd * remaining + offset_td
            hip_vel = vel_cmd + np.cross([0.0, 0.0, w_cmd], offset_td)
            target = hip_td + hip_vel * (swing_time / 2) + g.raibert_gain * (vel - vel_cmd)
            target += g.turn_gain * np.cross(vel, [0.0, 0.0, w_cmd])
            reach = target[:2] - hip_td[:2]
            norm = np.hypot(*reach)
            if norm > 0.22:
                target[:2] = hip_td[:2] + reach * (0.22 / norm)
            target[2] = FOOT_RADIUS
            s = leg_phase * leg_phase * (3.0 - 2.0 * leg_phase)
            ds = 6.0 * leg_phase * (1.0 - leg_phase) / swing_time
            start = self._liftoff[i]
            desired = start + (target - start) * s
            desired_vel = (target - start) * ds
            lift = 0.5 * (1.0 - np.cos(2.0 * np.pi * leg_phase))
            desired[2] = start[2] + (FOOT_RADIUS - start[2]) * s + g.swing_height * lift
            desired_vel[2] = (FOOT_RADIUS - start[2]) * ds + g.swing_height * np.pi * np.sin(
                2.0 * np.pi * leg_phase
            ) / swing_time
            foot_vel = jacobians[i] @ data.qvel
            cart = g.swing_kp * (desired - feet[i]) + g.swing_kd * (desired_vel - foot_vel)
            dofs = self._dofs[i]
            tau[3 * i : 3 * i + 3] = jacobians[i][:, dofs].T @ cart + data.qfrc_bias[dofs]
        self._swinging &= ~stance
        return tau
