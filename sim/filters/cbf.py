"""A LiDAR-distance control barrier function on the nearest reading: the common alternative users would pick.

With d the distance to the nearest reading, n the unit vector towards it and (cos theta, sin theta)
the heading, h = d - robot_radius - margin and dh/dt = -v (cos theta, sin theta) . n; the QP keeps
dh/dt >= -alpha h. Without a lead the robot is taken to sit where the scan was taken (d the nearest
range, n along its bearing); with one (``MotionLead``, the low-level policy's lag, as OCR reads
its value) d, n and theta are those of the pose the lead predicts in the scan's frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ocr_vn.runtime import MotionLead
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
        lead: reads the barrier at the pose the lead predicts (fed each step's pose); None: at the
            scan's origin.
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
        lead: MotionLead | None = None,
    ):
        if not (alpha > 0 and margin >= 0):
            raise ValueError(f"the CBF needs alpha > 0 (1/s) and margin >= 0 (m), got {alpha} and {margin}")
        self.bearings, self.robot_radius = np.asarray(lidar_bearings, dtype=float), robot_radius
        self.lo, self.hi, self.alpha, self.margin, self.lead = lo, hi, alpha, margin, lead

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        """``decide_many`` of one."""
        return self.decide_many([self], [nominal], [observation])[0]

    @classmethod
    def decide_many(
        cls,
        filters: Sequence[BarrierFilter],
        nominals: Sequence[np.ndarray],
        observations: Sequence[Observation],
    ) -> list[Decision]:
        """The decisions of many episodes' CBFs at one step: their conditions a . u >= b in array
        operations over the filters (one scan layout), then one QP call for all that intervene
        (per control box)."""
        if len({len(f.bearings) for f in filters} | {len(o.scan) for o in observations}) != 1:
            raise ValueError("the CBFs of one batch read one scan layout: their ray counts differ")
        a, b = _conditions(filters, observations)
        decisions: list[Decision | None] = [None] * len(filters)
        boxes: dict[tuple, list[int]] = {}
        for i, (f, nominal) in enumerate(zip(filters, nominals, strict=True)):
            if a[i] @ nominal >= b[i]:
                decisions[i] = Decision(nominal, False)
            else:
                boxes.setdefault((*f.lo, *f.hi), []).append(i)
        for box, rows in boxes.items():
            twists, _ = solve_halfspace_qp(
                np.array([nominals[i] for i in rows]), a[rows], b[rows], np.array(box[:2]), np.array(box[2:])
            )
            for i, twist in zip(rows, twists, strict=True):
                decisions[i] = Decision(twist, True)
        return decisions


def _conditions(
    filters: Sequence[BarrierFilter], observations: Sequence[Observation]
) -> tuple[np.ndarray, np.ndarray]:
    """a (N, 2) and b (N,) of every filter's barrier condition a . u >= b at this step."""
    scans = np.array([o.scan for o in observations], dtype=float)
    scans = np.where(np.isfinite(scans), scans, 0.0)  # a faulty reading counts as touching
    bearings = np.array([f.bearings for f in filters])
    # where each robot is, in its scan's frame: the scan's origin, or the pose its lead predicts
    ahead = np.zeros((len(filters), 3))
    for k, (f, o) in enumerate(zip(filters, observations, strict=True)):
        if f.lead is not None:
            f.lead.update(o.pose)
            ahead[k] = f.lead.advance(o.relative_state)
    led = np.array([f.lead is not None for f in filters])
    rows = np.arange(len(filters))
    if led.any():  # the ranges from each predicted position; the scans' own without a lead
        points = scans[..., None] * np.stack([np.cos(bearings), np.sin(bearings)], axis=-1)
        offsets = points - ahead[:, None, :2]
        distances = np.where(led[:, None], np.hypot(offsets[..., 0], offsets[..., 1]), scans)
    else:
        distances = scans
    nearest = np.argmin(distances, axis=1)
    d = distances[rows, nearest]
    h = d - np.array([f.robot_radius for f in filters]) - np.array([f.margin for f in filters])
    lateral = -np.cos(bearings[rows, nearest])
    if led.any():
        with np.errstate(divide="ignore", invalid="ignore"):  # d = 0 (a faulty reading): no direction
            towards = np.nan_to_num(offsets[rows, nearest] / d[:, None])
        led_lateral = -(np.cos(ahead[:, 2]) * towards[:, 0] + np.sin(ahead[:, 2]) * towards[:, 1])
        lateral = np.where(led, led_lateral, lateral)
    a = np.stack([lateral, np.zeros(len(rows))], axis=-1)
    return a, -np.array([f.alpha for f in filters]) * h
