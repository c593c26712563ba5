"""Failure function l(x) of docs/data.md: signed distance from the robot's disc to the obstacles."""

from __future__ import annotations

import numpy as np


def signed_distance(positions: np.ndarray, obstacles: np.ndarray, robot_radius: float) -> np.ndarray:
    """l at positions, negative inside the failure set.

    Args:
        positions: (..., 2) robot centres (m).
        obstacles: (n, 3) circles (cx, cy, r) in m, n >= 1.
        robot_radius: radius of the robot's disc (m).

    Returns:
        (...,) min_i (||p - c_i|| - r_i) - robot_radius, in m, float64.
    """
    obstacles = np.asarray(obstacles, dtype=np.float64)
    if obstacles.ndim != 2 or obstacles.shape[1] != 3 or len(obstacles) == 0:
        raise ValueError(f"obstacles must have shape (n >= 1, 3), got {obstacles.shape}")
    positions = np.asarray(positions, dtype=np.float64)
    offsets = positions[..., None, :] - obstacles[:, :2]
    distances = np.hypot(offsets[..., 0], offsets[..., 1]) - obstacles[:, 2]
    return distances.min(axis=-1) - robot_radius
