"""Lead for a robot that follows its commands late: the value is queried where the robot will be.

A low-level policy with rate limits or a yaw lag keeps moving the way it moved for a while after
the filter changes its command, so a value that assumes the command acts at once is read too late.
``MotionLead`` predicts the pose ``steps`` control periods ahead by repeating the motion of the
last ``steps`` periods (a constant-twist extrapolation on SE(2), exact on a unicycle's arc), and
the filter queries the value and solves its QP (eq. 15-16) at that pose. It is the simplest kind of
predictor for an input delay (for the kind that integrates the commands still in flight, see
Molnar, Ames and Orosz 2022, "Safety-Critical Control With Input Delay in Dynamic Environment"):
it extrapolates the motion already made, so it cannot foresee a reversal already commanded.
Repeating a whole span of past motion, rather than the last period's, averages a legged trunk's
stride-frequency sway out of the prediction.
"""

from __future__ import annotations

import math

import numpy as np

from ocr_vn.utils import wrap_angle


class MotionLead:
    """Moves states by the body-frame motion of the last ``steps`` control periods.

    Args:
        steps: n >= 1, the lead in control periods.
    """

    def __init__(self, steps: int):
        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f"the lead must be a whole number of control periods >= 1, got {steps!r}")
        self.steps = steps
        self._poses = [(0.0, 0.0, 0.0)] * (steps + 1)  # the last n + 1 poses, slot i % (n + 1)
        self.reset()

    def reset(self) -> None:
        """Forgets the poses: no lead until ``steps`` more periods are seen."""
        self._count = 0
        self._motion = (0.0, 0.0, 0.0)

    def update(self, pose: np.ndarray) -> None:
        """Adds this period's pose (3,) (m, m, rad, in any fixed frame; headings wrapped or not)."""
        x, y, theta = np.asarray(pose, dtype=np.float64).tolist()
        self._poses[self._count % (self.steps + 1)] = (x, y, theta)
        self._count += 1
        if self._count <= self.steps:
            return
        x0, y0, theta0 = self._poses[self._count % (self.steps + 1)]
        c0, s0 = math.cos(theta0), math.sin(theta0)
        dx, dy = x - x0, y - y0
        # (ahead m, left m, turn rad): the last n periods' motion in the frame the robot had then
        self._motion = (c0 * dx + s0 * dy, -s0 * dx + c0 * dy, wrap_angle(theta - theta0))

    def advance(self, state: np.ndarray) -> np.ndarray:
        """``state`` (3,) (m, m, rad, in any frame) moved by the motion of the last ``steps``
        periods, relative to its own heading, the heading wrapped to [-pi, pi) (unchanged until that
        many periods are seen)."""
        ahead, left, turn = self._motion
        x, y, theta = np.asarray(state, dtype=np.float64).tolist()
        c, s = math.cos(theta), math.sin(theta)
        return np.array([x + c * ahead - s * left, y + s * ahead + c * left, wrap_angle(theta + turn)])


def motion_lead(lead_time: float, control_period: float) -> MotionLead | None:
    """The lead of ``lead_time`` s (>= 0) at ``control_period`` s (> 0), rounded to the nearest
    whole number of periods; None for no lead (also for one under half a period)."""
    if not (math.isfinite(lead_time) and lead_time >= 0):
        raise ValueError(f"the lead must be a time >= 0 in s, got {lead_time}")
    if not control_period > 0:
        raise ValueError(f"control_period must be positive (s), got {control_period}")
    steps = math.floor(lead_time / control_period + 0.5)
    return MotionLead(steps) if steps else None
