"""Reading values and gradients off a solved grid (SPEC section 5).

The gradient is taken by central differences on the grid (one-sided at the x and y edges,
periodic in theta) and stored beside the value as one (Nx, Ny, Ntheta, 4) field, so that a single
trilinear interpolation returns V and grad V together.
"""

from __future__ import annotations

import numpy as np

from data.settings import GridSpec


def value_and_gradient(value: np.ndarray, grid: GridSpec) -> np.ndarray:
    """(Nx, Ny, Ntheta, 4) float32 field: V (m), dV/dpx, dV/dpy (1), dV/dtheta (m/rad).

    Args:
        value: (Nx, Ny, Ntheta) value grid in ``grid``'s convention.
    """
    if value.shape != grid.shape:
        raise ValueError(f"value grid has shape {value.shape}, the grid spec says {grid.shape}")
    v = np.asarray(value, dtype=np.float64)
    dx, dy, dtheta = grid.spacings()
    channels = [v]
    for axis, spacing in ((0, dx), (1, dy), (2, dtheta)):
        if axis in grid.periodic_dims:
            channels.append((np.roll(v, -1, axis=axis) - np.roll(v, 1, axis=axis)) / (2 * spacing))
        else:
            channels.append(np.gradient(v, spacing, axis=axis))
    return np.stack(channels, axis=-1).astype(np.float32)


def in_bounds(grid: GridSpec, states: np.ndarray) -> np.ndarray:
    """Whether states (..., 3) lie where the grid has data: inside [lo, hi] on non-periodic axes."""
    inside = np.ones(states.shape[:-1], dtype=bool)
    for axis in range(3):
        if axis not in grid.periodic_dims:
            inside &= (states[..., axis] >= grid.lo[axis]) & (states[..., axis] <= grid.hi[axis])
    return inside


def interpolate(field: np.ndarray, grid: GridSpec, states: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of a (Nx, Ny, Ntheta, C) field at states (..., 3).

    Periodic axes wrap; on the others the states must be in bounds (see ``in_bounds``), or a
    ValueError names the first one that is not.

    Returns:
        (..., C) float32.
    """
    states = np.asarray(states, dtype=np.float64)
    inside = in_bounds(grid, states)
    if not np.all(inside):
        bad = states[~inside][0]
        raise ValueError(f"state {bad.tolist()} lies outside the grid [{grid.lo}, {grid.hi}]")
    shape, spacings = grid.shape, grid.spacings()
    corners_index, corners_weight = [], []
    for axis in range(3):
        position = (states[..., axis] - grid.lo[axis]) / spacings[axis]
        if axis in grid.periodic_dims:
            lower = np.floor(position)
            i0 = lower.astype(np.int64) % shape[axis]
            i1 = (i0 + 1) % shape[axis]
        else:
            lower = np.clip(np.floor(position), 0, shape[axis] - 2)
            i0 = lower.astype(np.int64)
            i1 = i0 + 1
        weight = (position - lower).astype(np.float32)
        corners_index.append((i0, i1))
        corners_weight.append((1 - weight, weight))
    flat = field.reshape(-1, field.shape[-1])
    out = np.zeros(states.shape[:-1] + (field.shape[-1],), dtype=np.float32)
    for a in (0, 1):
        for b in (0, 1):
            base = (corners_index[0][a] * shape[1] + corners_index[1][b]) * shape[2]
            wab = corners_weight[0][a] * corners_weight[1][b]
            for c in (0, 1):
                w = wab * corners_weight[2][c]
                out += w[..., None] * flat[base + corners_index[2][c]]
    return out
