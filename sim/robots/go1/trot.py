"""A model-based trot for the Go1 that tracks a twist (v, w) (the analogue of Unitree's MPC).

Everything runs at the physics rate (500 Hz at the default 2 ms step), compiled with numba (the
vectors are 3-vectors, too small for numpy's per-call overhead to pay), with MuJoCo for the feet's
Jacobians:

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
   by the Lawson-Hanson method (``sim.robots.go1.nnls``), mapped to joint torques by tau = -J^T f.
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
x86_64, medians of three rounds): whole episodes at 50.5x real time unfiltered, 38.1x under the CBF
and 23.2x under OCR on the state estimate (17.0x, 15.2x and 11.4x before the law was compiled).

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
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numba
import numpy as np

from ocr_vn.spec import ControlBox
from sim.robots.go1.model import FOOT_RADIUS, STAND_HEIGHT, Go1Scene, apply_motor_torques
from sim.robots.go1.nnls import nnls
from sim.robots.go1.state import (
    COM,
    FEET,
    FOOT_VEL,
    JOINT_VEL,
    OMEGA,
    POS,
    ROT,
    TO_WORLD,
    VEL,
    EstimatedState,
    SensorSpec,
    TrueState,
)

GRAVITY = 9.81
# (4, 2) m, nominal foot positions under the hips in the trunk frame (x, y; z = 0)
HIP_OFFSETS = ((0.1881, -0.12675), (0.1881, 0.12675), (-0.1881, -0.12675), (-0.1881, 0.12675))
# the trot's diagonal pairs (indices into LEGS): FR and RL swing in the first half of the cycle
PAIR_A, PAIR_B = (0, 3), (1, 2)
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


# the layout of the controller's memory (``Go1Controller._memory``): the shaped command, its target,
# the gait clock, the position and yaw references, each leg's stance age (s), liftoff point and swing
V, W, TARGET_V, TARGET_W, PHASE, STANDING, REF_X, REF_Y, REF_YAW = 0, 1, 2, 3, 4, 5, 6, 7, 8
AGE, LIFTOFF, SWINGING, LAST_STANCE, MEMORY_SIZE = 9, 13, 25, 29, 30
# the layout of the controller's constants (``Go1Controller._settings``)
(PERIOD, HEIGHT, SWING_HEIGHT, MU, V_MAX, V_MIN, W_MAX, ACCEL, YAW_ACCEL, RAIBERT, TURN, LATERAL, COMPENSATE,
 MAX_REACH, SWING_KP, SWING_KD) = range(16)  # fmt: skip
# gains (3 each), then the planted time (s), the physics step, the nominal mass, the inertia (9), the
# wrench weights' square roots (6)
KP_POS, KD_POS, KP_ROT, KD_ROT, PLANTED_AFTER_S, DT, MASS = 16, 19, 22, 25, 28, 29, 30
INERTIA, WEIGHTS, SETTINGS_SIZE = 31, 40, 46
# the stance sets the gait clock returns: the pair FL + RR, the pair FR + RL, all four feet
STANCE_B, STANCE_A, STANCE_ALL = 0, 1, 2


class Go1Controller:
    """The trot controller on a ``Go1Scene``; call ``step(twist)`` once per control period.

    The control law runs compiled (numba), on the controller's memory and constants in arrays; each
    physics step calls MuJoCo for the feet's Jacobians, ``state.read`` for the trunk's state, and the
    compiled law for the motors' torques.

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
        self.max_speed = g.v_max
        self.max_yaw_rate = g.w_max
        model, data = scene.model, scene.data
        trunk = scene.robot_body
        # nominal mass and composite inertia: the controller's model excludes the payload
        base = model.body_mass[trunk] - scene.spec.payload
        mass = float(model.body_subtreemass[trunk] - model.body_mass[trunk] + base)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        inertia = full[3:6, 3:6] * (mass / float(model.body_subtreemass[trunk]))  # kg m^2, trunk frame
        self._settings = np.array(
            (g.period, g.height, g.swing_height, g.mu, g.v_max, g.v_min, g.w_max, g.accel, g.yaw_accel,
             g.raibert_gain, g.turn_gain, g.lateral_accel, float(g.compensate), g.max_reach, g.swing_kp,
             g.swing_kd, *g.kp_pos, *g.kd_pos, *g.kp_rot, *g.kd_rot,
             PLANTED_AFTER * 0.5 * g.period - 1e-9,  # s of stance before a foot is planted
             self.dt, mass, *inertia.ravel(),
             *np.sqrt([1.0, 1.0, 1.0, 20.0, 20.0, 10.0]))  # square roots of the wrench weights (N, N m)
        )  # fmt: skip
        assert len(self._settings) == SETTINGS_SIZE, "the settings' layout and their tuple disagree"
        self._model, self._data = model, data
        # rows 3i to 3i + 2: foot i's translational Jacobian; rows 12 + 3i to 14 + 3i its rotational
        # one, which only the state estimate reads (its feet roll)
        self._jacobians = jacobians = np.zeros((24, model.nv))
        # what the controller knows of the trunk: the truth, or the IMU and leg-kinematics estimate
        self.state = (
            TrueState(scene, jacobians[:12])
            if sensors is None
            else EstimatedState(scene, jacobians, sensors, self.dt)
        )
        self._jacobian_rows = [
            (jacobians[3 * i : 3 * i + 3], jacobians[12 + 3 * i : 15 + 3 * i] if sensors else None, site)
            for i, site in enumerate(scene.foot_sites.tolist())
        ]
        # the leg joints' modelled viscous damping and dry friction, which stance torques cancel
        self._joint_losses = np.stack([model.dof_damping[6:18], model.dof_frictionloss[6:18]])
        # the NNLS of the stance forces over the friction pyramid's edges (mu, 0, 1), (-mu, 0, 1),
        # (0, mu, 1), (0, -mu, 1), for 2 (trot) or 4 (standing) stance legs: the rows of the net
        # force (weighted) and of the regulariser (keeping forces small) are the same every step
        edges = np.array([[g.mu, 0.0, 1.0], [-g.mu, 0.0, 1.0], [0.0, g.mu, 1.0], [0.0, -g.mu, 1.0]]).T
        self._problems = []
        for n in (2, 4):
            lhs = np.zeros((6 + 4 * n, 4 * n))
            lhs[:3] = np.tile(edges, n) * self._settings[WEIGHTS : WEIGHTS + 3, None]
            lhs[6:] = 1e-2 * np.eye(4 * n)
            self._problems += [lhs, np.zeros(6 + 4 * n)]
        self._forces = np.zeros(16)  # the NNLS's solution
        self._memory = np.zeros(MEMORY_SIZE)
        self._planted = np.zeros(4)
        self.reset()

    def reset(self) -> None:
        """Restarts the gait standing, with the current pose as the reference."""
        m = self._memory
        m[:] = 0.0  # the shaped command and its target, the clock, the liftoff points, no swing
        m[STANDING], m[LAST_STANCE] = 1.0, STANCE_ALL
        # standing at rest: all four planted, as if each had stood for the time that takes
        m[AGE : AGE + 4] = self._settings[PLANTED_AFTER_S]
        self._planted[:] = 1.0
        self.state.reset()
        m[REF_X : REF_YAW + 1] = self.state.pose

    @property
    def command(self) -> np.ndarray:
        """(2,) the shaped (rate-limited) twist (v m/s, w rad/s) the trunk is tracking now."""
        return self._memory[V : W + 1].copy()

    @property
    def pose_estimate(self) -> np.ndarray | None:
        """(3,) the planar pose (x m, y m, yaw rad) the robot estimates from its IMU and legs; None
        when the controller reads the simulator's true state."""
        return self.state.pose if self.state.estimated else None

    @property
    def stance_problem(self) -> tuple[np.ndarray, np.ndarray]:
        """The stance-force NNLS of the last physics step, copies: lhs (6 + 4n, 4n) and rhs (6 + 4n,)
        for its n = 2 or 4 stance feet (before the first step: a standing problem of zero wrench)."""
        lhs2, rhs2, lhs4, rhs4 = self._problems
        lhs, rhs = (lhs4, rhs4) if self._memory[LAST_STANCE] == STANCE_ALL else (lhs2, rhs2)
        return lhs.copy(), rhs.copy()

    @property
    def standing(self) -> bool:
        """Whether the robot stands on all four feet (the gait is paused)."""
        return bool(self._memory[STANDING])

    @classmethod
    def step_many(cls, controllers: Sequence[Go1Controller], twists: np.ndarray) -> None:
        """Each controller's ``step`` with its row of ``twists`` (R, 2): a trot's kernel is one robot's."""
        for controller, twist in zip(controllers, np.asarray(twists, dtype=float), strict=True):
            controller.step(twist)

    def step(self, twist: np.ndarray) -> None:
        """Follows ``twist`` (v m/s, w rad/s) for one control period of physics steps.

        The twist is clipped to [v_min, v_max] x [-w_max, w_max]; contacts are fresh afterwards.
        """
        twist = np.asarray(twist, dtype=float).reshape(2)
        if not np.all(np.isfinite(twist)):
            raise ValueError(f"twist must be finite, got {twist}")
        g = self.gait
        v, w = min(max(float(twist[0]), g.v_min), g.v_max), min(max(float(twist[1]), -g.w_max), g.w_max)
        # the turn's centripetal acceleration v |w| is capped by slowing down, never by turning less
        if abs(v * w) > g.lateral_accel:
            v = g.lateral_accel / abs(w)
        self._memory[TARGET_V], self._memory[TARGET_W] = v, w
        model, data, read, jac_site = self._model, self._data, self.state.read, mujoco.mj_jacSite
        memory, planted, settings, jacobians = self._memory, self._planted, self._settings, self._jacobians
        lhs2, rhs2, lhs4, rhs4 = self._problems
        estimated, forces, losses = self.state.estimated, self._forces, self._joint_losses
        qfrc_bias, qvel, ctrl = data.qfrc_bias, data.qvel, data.ctrl
        for _ in range(self.substeps):
            mujoco.mj_step1(model, data)
            for rows, rotational, site in self._jacobian_rows:
                jac_site(model, data, rows, rotational, site)
            trunk = read(planted).values
            iterations = _control(
                memory, planted, settings, trunk, lhs2, rhs2, lhs4, rhs4, forces, jacobians, losses,
                qfrc_bias, qvel, ctrl, estimated,
            )  # fmt: skip
            if iterations < 0:
                raise RuntimeError(f"the stance-force NNLS did not converge in {NNLS_ITERATIONS} iterations")
            mujoco.mj_step2(model, data)
        mujoco.mj_forward(model, data)


NNLS_ITERATIONS = 200

# The kernels below are compiled once per process (about 5 s), not cached on disk: they call jitted
# code of other modules (the NNLS, the motors' clip) and read the state's layout, and numba's cache
# would not see a change there (it checks the caller's own file only).


@numba.njit
def _clip(x: float, bound: float) -> float:
    """x clipped to [-bound, bound] (bound >= 0)."""
    return min(max(x, -bound), bound)


@numba.njit
def _wrap(theta: float) -> float:
    """theta wrapped to [-pi, pi) (``ocr_vn.utils.wrap_angle``)."""
    return (theta + math.pi) % (2 * math.pi) - math.pi


@numba.njit
def _in_stance(leg: int, stance: int) -> bool:
    """Whether ``leg`` (index into ``LEGS``) stands in the stance set ``stance`` (``STANCE_*``)."""
    if stance == STANCE_ALL:
        return True
    in_a = leg == PAIR_A[0] or leg == PAIR_A[1]
    return in_a if stance == STANCE_A else not in_a


@numba.njit
def _control(
    memory, planted, settings, trunk, lhs2, rhs2, lhs4, rhs4, forces, jacobians, losses, qfrc_bias, qvel,
    ctrl, estimated,
) -> int:  # fmt: skip
    """One physics step of the trot: shapes the command, moves the gait clock, and writes the motors'
    torques (N m) into ``ctrl`` (12,) for the reading ``trunk`` (``state.TrunkState.values``).

    Returns the stance-force NNLS's iteration count (negative: it did not converge).
    """
    dt = settings[DT]
    rot, vel, omega, pos = trunk[ROT:POS], trunk[VEL:OMEGA], trunk[OMEGA:FEET], trunk[POS:VEL]
    # 1. command shaping: rate limits towards the target; while the speed ramps down, the turn may
    # only tighten as far as the lateral cap allows
    v = memory[V] + _clip(memory[TARGET_V] - memory[V], settings[ACCEL] * dt)
    w = memory[W] + _clip(memory[TARGET_W] - memory[W], settings[YAW_ACCEL] * dt)
    speed = max(v, vel[0] * rot[0] + vel[1] * rot[3])
    if abs(speed * w) > settings[LATERAL]:
        w = _clip(w, settings[LATERAL] / speed)
    memory[V], memory[W] = v, w
    yaw = math.atan2(rot[3], rot[0])
    vel_cmd = (v * math.cos(yaw), v * math.sin(yaw), 0.0)
    yaw_rate = rot[6] * omega[0] + rot[7] * omega[1] + rot[8] * omega[2]
    # 2. the gait clock; the feet the state estimate may take to stand still next step: past the
    # touchdown's slip (the first 30 % of a stance, where the feet still move at 0.1-0.9 m/s)
    stance = _advance_gait(memory, settings, pos, yaw, math.hypot(vel[0], vel[1]), yaw_rate)
    memory[LAST_STANCE] = stance
    for i in range(4):
        if _in_stance(i, stance):
            memory[AGE + i] += dt
        else:
            memory[AGE + i] = 0.0
        planted[i] = 1.0 if _in_stance(i, stance) and memory[AGE + i] >= settings[PLANTED_AFTER_S] else 0.0
    # 3.-5. (12,) N, the force each leg is to exert at its foot, (x, y, z) per leg in the state's frame
    force, torque = _wrench(memory, settings, rot, yaw, pos, vel, omega, vel_cmd, w)
    foot_forces = np.zeros(12)
    iterations = _stance_forces(
        foot_forces, stance, trunk, settings, force, torque, lhs2, rhs2, lhs4, rhs4, forces
    )
    _swing_forces(foot_forces, stance, trunk, memory, settings, vel_cmd, w)
    if estimated:  # into MuJoCo's world frame, where the Jacobians are
        m = trunk[TO_WORLD : TO_WORLD + 9]
        for i in range(4):
            fx, fy, fz = foot_forces[3 * i], foot_forces[3 * i + 1], foot_forces[3 * i + 2]
            for r in range(3):
                foot_forces[3 * i + r] = m[3 * r] * fx + m[3 * r + 1] * fy + m[3 * r + 2] * fz
    # tau = J_legs^T f: the feet's Jacobian on the leg joints is block diagonal (a foot moves with its
    # own leg's joints only)
    tau = np.zeros(12)
    for i in range(4):
        for j in range(3 * i, 3 * i + 3):
            total = 0.0
            for r in range(3 * i, 3 * i + 3):
                total += foot_forces[r] * jacobians[r, 6 + j]
            tau[j] = total
    for i in range(4):
        for j in range(3 * i, 3 * i + 3):
            if not _in_stance(i, stance):  # gravity and Coriolis of the swing legs
                tau[j] += qfrc_bias[6 + j]
            elif settings[COMPENSATE]:  # the stance joints' viscous and dry friction, from the model
                qd = trunk[JOINT_VEL + j]
                tau[j] += losses[0, j] * qd + losses[1, j] * math.tanh(qd / 0.05)
    apply_motor_torques(tau, qvel, ctrl)
    return iterations


@numba.njit
def _advance_gait(memory, settings, pos, yaw, speed, yaw_rate) -> int:
    """Moves the gait clock one step; returns the stance set (``STANCE_*``).

    With a zero command and a trunk nearly at rest the robot stands at the next touchdown, and
    trots again from a standstill when a command arrives."""
    idle = (
        abs(memory[TARGET_V]) < 0.02
        and abs(memory[TARGET_W]) < 0.05
        and memory[V] == 0.0
        and memory[W] == 0.0
    )
    if memory[STANDING]:
        if idle:
            return STANCE_ALL
        memory[STANDING], memory[PHASE] = 0.0, 0.0
    else:
        before = memory[PHASE]
        phase = (before + settings[DT] / settings[PERIOD]) % 1.0
        memory[PHASE] = phase
        touchdown = (before < 0.5 <= phase) or phase < before
        if touchdown and idle and speed < 0.15 and abs(yaw_rate) < 0.3:
            # stand where the robot is: pulling back to the integrated reference would walk it
            memory[STANDING], memory[PHASE] = 1.0, 0.0
            memory[REF_X], memory[REF_Y], memory[REF_YAW] = pos[0], pos[1], yaw
            return STANCE_ALL
    return STANCE_B if memory[PHASE] < 0.5 else STANCE_A


@numba.njit
def _wrench(memory, settings, rot, yaw, pos, vel, omega, vel_cmd, w_cmd):
    """The desired net force (3-tuple) N and torque (3-tuple) N m on the trunk in the state's frame
    (the world's as the robot knows it): a PD on the height, attitude, planar velocity and (lightly)
    on the position and yaw integrated from the shaped command; ``omega`` is in the trunk frame."""
    dt, mass = settings[DT], settings[MASS]
    # references integrated from the shaped command, kept within reach of the trunk
    memory[REF_X] += vel_cmd[0] * dt
    memory[REF_Y] += vel_cmd[1] * dt
    ex, ey = memory[REF_X] - pos[0], memory[REF_Y] - pos[1]
    distance = math.hypot(ex, ey)
    if distance > 0.1:
        ex, ey = ex * (0.1 / distance), ey * (0.1 / distance)
        memory[REF_X], memory[REF_Y] = pos[0] + ex, pos[1] + ey
    memory[REF_YAW] = _wrap(memory[REF_YAW] + w_cmd * dt)
    yaw_error = _clip(_wrap(memory[REF_YAW] - yaw), 0.2)
    memory[REF_YAW] = _wrap(yaw + yaw_error)
    # plus the centripetal acceleration of the commanded arc, w x v, as a feedforward
    kp, kd = settings[KP_POS : KP_POS + 3], settings[KD_POS : KD_POS + 3]
    force = (
        mass * (kp[0] * ex + kd[0] * (vel_cmd[0] - vel[0]) - w_cmd * vel_cmd[1]),
        mass * (kp[1] * ey + kd[1] * (vel_cmd[1] - vel[1]) + w_cmd * vel_cmd[0]),
        mass * (kp[2] * (settings[HEIGHT] - pos[2]) + kd[2] * (vel_cmd[2] - vel[2]) + GRAVITY),
    )
    # attitude error: the rotation vector from the trunk to the level frame of the reference yaw,
    # the skew part of Rz(yaw + yaw_error) rot^T, in the state's frame
    c, s = math.cos(yaw + yaw_error), math.sin(yaw + yaw_error)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        rot[0],
        rot[1],
        rot[2],
        rot[3],
        rot[4],
        rot[5],
        rot[6],
        rot[7],
        rot[8],
    )
    ax = 0.5 * (r12 - (s * r20 + c * r21))
    ay = 0.5 * ((c * r20 - s * r21) - r02)
    az = 0.5 * ((s * r00 + c * r01) - (c * r10 - s * r11))
    kp, kd = settings[KP_ROT : KP_ROT + 3], settings[KD_ROT : KD_ROT + 3]
    alpha0 = kp[0] * (r00 * ax + r10 * ay + r20 * az) + kd[0] * (r20 * w_cmd - omega[0])
    alpha1 = kp[1] * (r01 * ax + r11 * ay + r21 * az) + kd[1] * (r21 * w_cmd - omega[1])
    alpha2 = kp[2] * (r02 * ax + r12 * ay + r22 * az) + kd[2] * (r22 * w_cmd - omega[2])
    inertia = settings[INERTIA : INERTIA + 9]
    i0 = inertia[0] * alpha0 + inertia[1] * alpha1 + inertia[2] * alpha2
    i1 = inertia[3] * alpha0 + inertia[4] * alpha1 + inertia[5] * alpha2
    i2 = inertia[6] * alpha0 + inertia[7] * alpha1 + inertia[8] * alpha2
    torque = (r00 * i0 + r01 * i1 + r02 * i2, r10 * i0 + r11 * i1 + r12 * i2, r20 * i0 + r21 * i1 + r22 * i2)
    return force, torque


@numba.njit
def _stance_forces(foot_forces, stance, trunk, settings, force, torque, lhs2, rhs2, lhs4, rhs4, beta) -> int:
    """Writes the stance feet's forces into ``foot_forces`` (12,): minus the ground reaction forces
    of the friction-pyramid NNLS (so that tau = -J^T f). Returns the NNLS's iteration count."""
    lhs, rhs = (lhs4, rhs4) if stance == STANCE_ALL else (lhs2, rhs2)
    mu, weights = settings[MU], settings[WEIGHTS : WEIGHTS + 6]
    w3, w4, w5 = weights[3], weights[4], weights[5]
    cx, cy, cz = trunk[COM], trunk[COM + 1], trunk[COM + 2]
    # the torque rows: (foot - com) x edge for each stance foot's four edges, weighted
    k = 0
    for i in range(4):
        if not _in_stance(i, stance):
            continue
        a, b, c = trunk[FEET + 3 * i] - cx, trunk[FEET + 3 * i + 1] - cy, trunk[FEET + 3 * i + 2] - cz
        col = 4 * k
        lhs[3, col], lhs[3, col + 1], lhs[3, col + 2], lhs[3, col + 3] = (
            w3 * b,
            w3 * b,
            w3 * (b - c * mu),
            w3 * (b + c * mu),
        )
        lhs[4, col], lhs[4, col + 1] = w4 * (c * mu - a), w4 * (-c * mu - a)
        lhs[4, col + 2], lhs[4, col + 3] = w4 * -a, w4 * -a
        lhs[5, col], lhs[5, col + 1] = w5 * -(b * mu), w5 * (b * mu)
        lhs[5, col + 2], lhs[5, col + 3] = w5 * (a * mu), w5 * -(a * mu)
        k += 1
    for r in range(3):
        rhs[r] = weights[r] * force[r]
        rhs[3 + r] = weights[3 + r] * torque[r]
    beta = beta[: lhs.shape[1]]
    iterations = nnls(lhs, rhs, beta, NNLS_ITERATIONS)
    k = 0
    for i in range(4):
        if not _in_stance(i, stance):
            continue
        b0, b1, b2, b3 = beta[4 * k], beta[4 * k + 1], beta[4 * k + 2], beta[4 * k + 3]
        foot_forces[3 * i] = -(mu * b0 - mu * b1)
        foot_forces[3 * i + 1] = -(mu * b2 - mu * b3)
        foot_forces[3 * i + 2] = -(b0 + b1 + b2 + b3)
        k += 1
    return iterations


@numba.njit
def _swing_forces(foot_forces, stance, trunk, memory, settings, vel_cmd, w_cmd) -> None:
    """Writes the swing feet's forces into ``foot_forces`` (12,): Raibert targets, a Cartesian PD."""
    for i in range(4):
        if _in_stance(i, stance):
            memory[SWINGING + i] = 0.0
    if stance == STANCE_ALL:
        return
    rot, pos, vel = trunk[ROT:POS], trunk[POS:VEL], trunk[VEL:OMEGA]
    period, phase = settings[PERIOD], memory[PHASE]
    swing_time, kp, kd = 0.5 * period, settings[SWING_KP], settings[SWING_KD]
    raibert, turn, reach = settings[RAIBERT], settings[TURN], settings[MAX_REACH]
    for i in range(4):
        if _in_stance(i, stance):
            continue
        leg_phase = (phase if _in_stance(i, STANCE_A) else phase - 0.5) / 0.5  # in [0, 1)
        foot = trunk[FEET + 3 * i : FEET + 3 * i + 3]
        liftoff = memory[LIFTOFF + 3 * i : LIFTOFF + 3 * i + 3]
        if not memory[SWINGING + i]:
            memory[SWINGING + i] = 1.0
            liftoff[:] = foot
        # the hip's position and velocity at touchdown, the trunk moving on the commanded twist
        remaining = (1.0 - leg_phase) * swing_time
        hx, hy = HIP_OFFSETS[i]
        ox, oy = rot[0] * hx + rot[1] * hy, rot[3] * hx + rot[4] * hy
        c, s = math.cos(w_cmd * remaining), math.sin(w_cmd * remaining)
        ox, oy = c * ox - s * oy, s * ox + c * oy
        hip_x, hip_y = pos[0] + vel_cmd[0] * remaining + ox, pos[1] + vel_cmd[1] * remaining + oy
        # Raibert: the neutral point, velocity feedback and a shift out of the turn (v x w)
        tx = hip_x + (vel_cmd[0] - w_cmd * oy) * (swing_time / 2) + raibert * (vel[0] - vel_cmd[0])
        ty = hip_y + (vel_cmd[1] + w_cmd * ox) * (swing_time / 2) + raibert * (vel[1] - vel_cmd[1])
        tx, ty = tx + turn * vel[1] * w_cmd, ty - turn * vel[0] * w_cmd
        reach_x, reach_y = tx - hip_x, ty - hip_y
        norm = math.hypot(reach_x, reach_y)
        if norm > reach:
            tx, ty = hip_x + reach_x * (reach / norm), hip_y + reach_y * (reach / norm)
        # smoothstep from the liftoff point to the target on the ground, a raised cosine of
        # swing_height on top
        s = leg_phase * leg_phase * (3.0 - 2.0 * leg_phase)
        ds = 6.0 * leg_phase * (1.0 - leg_phase) / swing_time
        x0, y0, z0 = liftoff[0], liftoff[1], liftoff[2]
        dx, dy, dz = tx - x0, ty - y0, FOOT_RADIUS - z0
        angle = 2.0 * math.pi * leg_phase
        lift = 0.5 * settings[SWING_HEIGHT] * (1.0 - math.cos(angle))
        lift_vel = settings[SWING_HEIGHT] * math.pi * math.sin(angle) / swing_time
        vx, vy, vz = trunk[FOOT_VEL + 3 * i], trunk[FOOT_VEL + 3 * i + 1], trunk[FOOT_VEL + 3 * i + 2]
        foot_forces[3 * i] = kp * (x0 + dx * s - foot[0]) + kd * (dx * ds - vx)
        foot_forces[3 * i + 1] = kp * (y0 + dy * s - foot[1]) + kd * (dy * ds - vy)
        foot_forces[3 * i + 2] = kp * (z0 + dz * s + lift - foot[2]) + kd * (dz * ds + lift_vel - vz)
