"""The oracle: OCR's filter on the exact value of the true scene instead of the network.

``ExactValue`` answers ``SafetyFilter``'s value-function call from an exact grid of the scene's
true obstacles (``sim.filters.grids``), queried at the true pose, so that the oracle runs the
runtime's own filter (its estimator, objective, records) and differs from OCR by the learned value
alone. Its bound comes from an estimator-like source: ``LatticeEstimator`` rounds OCR's
``DisturbanceEstimator`` up to a 3 x 3 lattice over the trained range (``oracle``), ``FixedBound``
is one bound (``oracle_fixed``).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from data.fields import PointSampler
from ocr_vn.runtime import BoundEstimate, DisturbanceEstimator
from ocr_vn.spec import DeploymentSpec
from sim.filters.grids import OracleGrids


def lattice(lo: np.ndarray, hi: np.ndarray, points: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The per-axis lattice values over the trained range: two (points,) arrays (m/s, rad/s)."""
    return np.linspace(lo[0], hi[0], points), np.linspace(lo[1], hi[1], points)


def lattice_bound(estimate: np.ndarray, axes: tuple[Sequence[float], Sequence[float]]) -> np.ndarray:
    """(2,) the lattice point at or above ``estimate`` (2,) on each axis (the top one beyond it);
    ``axes`` are ``lattice``'s, as arrays or lists.

    An estimate above the lattice's top (outside the trained range) gets the top: the estimator
    clips it there for OCR as well, and the record says so.
    """
    chosen = []
    for value, axis in zip(np.asarray(estimate, dtype=float).tolist(), axes, strict=True):
        # searchsorted's left side, on floats; a NaN, which it sorts last, gets the top
        index = len(axis) - 1 if math.isnan(value) else min(bisect.bisect_left(axis, value), len(axis) - 1)
        chosen.append(float(axis[index]))
    return np.array(chosen)


class LatticeEstimator:
    """OCR's ``DisturbanceEstimator``, its bound rounded up to the lattice (``lattice_bound``).

    Args:
        estimator: fed the pose estimate and the applied twist, as OCR's is.
        points: lattice points per axis over the estimator's trained range (3).
    """

    def __init__(self, estimator: DisturbanceEstimator, points: int = 3):
        self.estimator = estimator
        # the lattice's values as floats, which lattice_bound bisects
        self.axes = tuple(axis.tolist() for axis in lattice(estimator.bound_lo, estimator.bound_hi, points))

    def update(self, state: np.ndarray, applied_twist: np.ndarray | None) -> BoundEstimate:
        """``DisturbanceEstimator.update`` with ``bound`` on the lattice (``raw`` and ``clipped`` kept)."""
        estimate = self.estimator.update(state, applied_twist)
        return BoundEstimate(
            lattice_bound(estimate.bound, self.axes), estimate.raw, estimate.clipped, estimate.ready
        )


class FixedBound:
    """An estimator-like source of one fixed bound (2,) (m/s, rad/s)."""

    def __init__(self, bound: np.ndarray):
        self.bound = np.asarray(bound, dtype=float)

    def update(self, state: np.ndarray, applied_twist: np.ndarray | None) -> BoundEstimate:
        return BoundEstimate(self.bound.copy(), self.bound.copy(), False, True)


class ExactValue:
    """V and dV/dx_r of the true scene, in place of ``ValueFunction`` for ``SafetyFilter``.

    Before each filter call, ``locate(true_pose, relative_state)`` says where the robot truly is;
    the call then returns the exact V there (for the bound it is given) and its gradient rotated
    into the frame of ``relative_state`` (the one the filter's QP works in). Outside the grid, V
    is +inf (the filter passes the nominal twist).

    Args:
        obstacles: (n, 3) the scene's true circles (cx, cy, r) m.
        spec: the contract the filter reads (LiDAR, control box, trained ranges, robot radius).
        grids: the exact grids (solved or loaded on the first use of each bound).
        margin: m, the level V is compared with (``delta``): a cushion for the grid's
            interpolation error.
    """

    def __init__(self, obstacles: np.ndarray, spec: DeploymentSpec, grids: OracleGrids, margin: float = 0.1):
        self.obstacles, self.spec, self.grids, self.delta = obstacles, spec, grids, float(margin)
        self._pose = np.zeros(3)
        self._sampler = PointSampler(grids.grid)
        self._flat: dict[bytes, np.ndarray] = {}  # bound's bytes -> its field, (Nx Ny Ntheta, 4)

    def locate(self, true_pose: np.ndarray, relative_state: np.ndarray) -> None:
        """Sets the true pose (3,) for the next call, and the frame of ``relative_state`` (3,)."""
        self._pose = np.asarray(true_pose, dtype=float)
        self._frame_heading = float(self._pose[2] - relative_state[2])

    def __call__(
        self, relative_state: np.ndarray, bound: np.ndarray, scan: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """(V m, dV/dx_r (3,)) at the located true pose for ``bound`` (2,); ``scan`` is not read."""
        if not self._sampler.inside(self._pose.tolist()):
            return float("inf"), np.zeros(3)
        key = np.asarray(bound, dtype=np.float64).tobytes()
        flat = self._flat.get(key)
        if flat is None:  # a bound's first call: the grid (solved, loaded or shared), then a view
            field = self.grids.field(self.obstacles, bound, self.spec.control, self.spec.robot_radius)
            field = np.ascontiguousarray(field, dtype=np.float32)
            flat = self._flat[key] = field.reshape(-1, field.shape[-1])
        value, gx, gy, gtheta = self._sampler(flat, self._pose[None]).tolist()
        c, s = math.cos(self._frame_heading), math.sin(self._frame_heading)
        # world xy = frame xy + R(frame heading) x_r xy, so dV/dx_r xy = R^T dV/dxy
        return value, np.array([c * gx + s * gy, -s * gx + c * gy, gtheta])
