"""A LiDAR-distance control barrier function on the nearest reading: the common alternative users would pick.

With d the nearest reading and b its bearing, h = d - robot_radius - margin and dh/dt = -v cos(b),
the QP keeps dh/dt >= -alpha h.
"""

from __future__ import annotations

import numpy as np

from ocr_vn.runtime.qp import solve_halfspace_qp
from sim.types import Decision, Observation


class BarrierFilter:
    """The CBF filter (a ``sim.types.Filter``; it keeps no records).

    Args:
        lidar_bearings: (num_rays,) rad, the rays' bearings in the robot's frame.
        robot_radius: m.
        lo, hi: (2,) the control box (v m/s, w rad/s).
        alpha: 1/s, the barrier's class-K gain.
        margin: m added to the robot radius.
    """

    delta = None

    def __init__(
        self,
        lidar_bearings: np.ndarray,
        robot_radius: float,
        lo: np.ndarray,
        hi: np.ndarray,
        alpha: float = 1.0,
        margin: float = 0.1,
    ):
        self.bearings, self.robot_radius = lidar_bearings, robot_radius
        self.lo, self.hi, self.alpha, self.margin = lo, hi, alpha, margin

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        scan = np.where(np.isfinite(observation.scan), observation.scan, 0.0)
        nearest = int(np.argmin(scan))
        h = scan[nearest] - self.robot_radius - self.margin
        a = np.array([-np.cos(self.bearings[nearest]), 0.0])
        if a @ nominal >= -self.alpha * h:
            return Decision(nominal, False)
        twist, _ = solve_halfspace_qp(nominal, a, -self.alpha * h, self.lo, self.hi)
        return Decision(twist, True)
