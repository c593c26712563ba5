"""Low-level trackers: follow a commanded twist through traction-limited forces (SPEC section 10).

The tracker pushes the robot's planar velocity towards the commanded one (v along the heading,
no sideways velocity) with a force tuned for the nominal Go1 mass, limited by traction,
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

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.scene import GO1_MASS, Scene

GRAVITY = 9.81
LEG_FORCE_LIMIT = 1.2 * GO1_MASS * GRAVITY  # N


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
    """Applies one tracker to a scene; call ``step(twist)`` once per control period."""

    def __init__(self, scene: Scene, name: str, control_period: float):
        if name not in TRACKERS:
            raise ValueError(f"tracker {name!r} not found; available trackers: {sorted(TRACKERS)}")
        self.scene = scene
        self.spec = TRACKERS[name]
        self.control_period = control_period
        self.substeps = max(1, round(control_period / scene.model.opt.timestep))
        self._command = np.zeros(2)
        self._force_limit = min(scene.spec.friction * scene.spec.mass * GRAVITY, LEG_FORCE_LIMIT)
        self._torque_limit = self._force_limit * scene.spec.robot_radius
        # the gains are tuned for the nominal robot: a payload is not compensated
        self._mass = GO1_MASS
        self._inertia = GO1_MASS * scene.spec.robot_radius**2 / 2

    def step(self, twist: np.ndarray) -> None:
        """Follows ``twist`` (v m/s, w rad/s) for one control period of physics substeps."""
        if self.spec.lag > 0:
            alpha = self.control_period / (self.spec.lag + self.control_period)
            self._command = self._command + alpha * (np.asarray(twist, dtype=float) - self._command)
        else:
            self._command = np.asarray(twist, dtype=float)
        model, data = self.scene.model, self.scene.data
        v, w = self._command
        for _ in range(self.substeps):
            yaw = data.qpos[2]
            desired = v * np.array([np.cos(yaw), np.sin(yaw)])
            force = self._mass * self.spec.gain * (desired - data.qvel[:2])
            norm = float(np.hypot(*force))
            if norm > self._force_limit:
                force *= self._force_limit / norm
            torque = np.clip(
                self._inertia * self.spec.yaw_gain * (w - data.qvel[2]),
                -self._torque_limit,
                self._torque_limit,
            )
            data.ctrl[:] = (force[0], force[1], torque)
            mujoco.mj_step(model, data)
        # contacts after mj_step describe the state before integration; refresh them
        mujoco.mj_forward(model, data)
