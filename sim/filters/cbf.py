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
        a, b = self.condition(observation)
        if a @ nominal >= b:
            return Decision(nominal, False)
        twists, _ = solve_halfspace_qp(np.array([nominal]), np.array([a]), np.array([b]), self.lo, self.hi)
        return Decision(twists[0], True)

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
        """The decisions of many episodes' CBFs at one step: their conditions in array operations
        (``_conditions``), then one QP call for all that intervene (per control box). The QP's rows
        do not mix, so each decision is the one ``__call__`` makes (``tests/test_lockstep.py``)."""
        decisions: list[Decision | None] = [None] * len(filters)
        boxes: dict[tuple, list[tuple[int, np.ndarray, float]]] = {}
        conditions = _conditions(filters, observations)
        for i, (f, nominal, (a, b)) in enumerate(zip(filters, nominals, conditions, strict=True)):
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


def _conditions(
    filters: Sequence[BarrierFilter], observations: Sequence[Observation]
) -> list[tuple[np.ndarray, float]]:
    """Every filter's ``condition``, in array operations over the filters when their scans have one
    size (each row takes ``condition``'s floating-point operations), else one by one."""
    if len({len(o.scan) for o in observations} | {len(f.bearings) for f in filters}) != 1:
        return [f.condition(o) for f, o in zip(filters, observations, strict=True)]
    scans = np.array([o.scan for o in observations])
    scans = np.where(np.isfinite(scans), scans, 0.0)
    nearest = np.argmin(scans, axis=1)
    h = scans[np.arange(len(scans)), nearest] - np.array([f.robot_radius for f in filters])
    h = h - np.array([f.margin for f in filters])
    lateral = -np.cos([f.bearings[i] for f, i in zip(filters, nearest.tolist(), strict=True)])
    b = -np.array([f.alpha for f in filters]) * h
    return [(np.array([a, 0.0]), c) for a, c in zip(lateral.tolist(), b.tolist(), strict=True)]
