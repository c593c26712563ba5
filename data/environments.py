"""Random environments (docs/data.md) as a pure function of (seed, split, index)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data.settings import EnvironmentRanges

# one reader each: train (fitting), val (model selection), calib (calibration), test (the held-out
# check that no other stage reads); a split's position is its seed code, so new ones go last
SPLITS = ("train", "val", "calib", "test")


@dataclass(frozen=True)
class Environment:
    """One environment e = (obstacles, dbar).

    Attributes:
        obstacles: (n, 3) float64 circles (cx, cy, r) in m.
        disturbance_bound: (2,) float64 (dbar_xy in m/s, dbar_theta in rad/s).
    """

    obstacles: np.ndarray
    disturbance_bound: np.ndarray


def sample_environment(ranges: EnvironmentRanges, seed: int, split: str, index: int) -> Environment:
    """Draws environment ``index`` of ``split``; the same arguments always give the same environment.

    The random stream is seeded by (seed, split code, index), so environments can be generated
    alone, in any order, and the streams of two splits never coincide.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if index < 0:
        raise ValueError(f"environment index must be non-negative, got {index}")
    rng = np.random.default_rng([seed, SPLITS.index(split), index])
    n = int(rng.integers(ranges.num_obstacles[0], ranges.num_obstacles[1], endpoint=True))
    centers = rng.uniform(*ranges.obstacle_center, size=(n, 2))
    radii = rng.uniform(*ranges.obstacle_radius, size=(n, 1))
    dbar = np.array([rng.uniform(*ranges.dbar_xy), rng.uniform(*ranges.dbar_theta)])
    return Environment(obstacles=np.hstack([centers, radii]), disturbance_bound=dbar)
