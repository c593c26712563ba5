"""A LiDAR-distance control barrier function on the nearest reading: the common alternative users would pick.

With d the nearest reading and b its bearing, h = d - robot_radius - margin and dh/dt = -v cos(b),
the QP keeps dh/dt >= -alpha h.
"""

from __future__ import annotations

from collections.abc import Sequence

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
        return self.decide_many([self], [nominal], [observation])[0]

    def condition(self, observation: Observation) -> tuple[np.ndarray, float]:
        """The barrier condition a . u >= b of this step: a (2,) and b (m/s)."""
        scan = np.where(np.isfinite(observation.scan), observation.scan, 0.0)
        nearest = int(np.argmin(scan))
        h = scan[nearest] - self.robot_radius - self.margin
        return np.array([-np.cos(self.bearings[nearest]), 0.0]), -self.alpha * h

    @classmethod
    def decide_many(
        cls,
        filters: Sequence[BarrierFilter],
        nominals: Sequence[np.ndarray],
        observations: Sequence[Observation],
    ) -> list[Decision]:
        """The decisions of many episodes' CBFs at one step: one QP call for all that intervene
        (per control box). The QP's rows do not mix, so each decision is its own call's."""
        decisions: list[Decision | None] = [None] * len(filters)
        boxes: dict[tuple, list[tuple[int, np.ndarray, float]]] = {}
        for i, (f, nominal, observation) in enumerate(zip(filters, nominals, observations, strict=True)):
            a, b = f.condition(observation)
            if a @ nominal >= b:
                decisions[i] = Decision(nominal, False)
            else:
                boxes.setdefault((*f.lo, *f.hi), []).append((i, a, b))
        for box, members in boxes.items():
            rows = [i for i, _, _ in members]
            twists, _ = solve_halfspace_qp(
                np.array([nominals[i] for i in rows]), np.array([a for _, a, _ in members]),
                np.array([b for _, _, b in members]), np.array(box[:2]), np.array(box[2:]),
            )  # fmt: skip
            for i, twist in zip(rows, twists, strict=True):
                decisions[i] = Decision(twist, True)
        return decisions
