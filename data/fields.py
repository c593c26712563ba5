"""Reading values and gradients off a solved grid (docs/data.md).

The gradient is taken by central differences on the grid (one-sided at the x and y edges,
periodic in theta) and stored beside the value as one (Nx, Ny, Ntheta, 4) field, so that a single
trilinear interpolation returns V and grad V together.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numba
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
    ValueError names the first one that is not. The weights are float32, multiplied out per corner
    and summed corner by corner in float32 (``_trilinear``).

    Returns:
        (..., C) float32.
    """
    states = np.asarray(states, dtype=np.float64)
    inside = in_bounds(grid, states)
    if not np.all(inside):
        bad = states[~inside][0]
        raise ValueError(f"state {bad.tolist()} lies outside the grid [{grid.lo}, {grid.hi}]")
    flat = np.ascontiguousarray(field, dtype=np.float32).reshape(-1, field.shape[-1])
    out = _trilinear(flat, *_lattice(grid), states.reshape(-1, 3))
    return out.reshape(states.shape[:-1] + (field.shape[-1],))


class PointSampler:
    """``interpolate`` at one state at a time (a control loop's query): the grid's bounds and
    lattice are read once, the bounds checked on floats; the same arithmetic as ``interpolate``.

    Args:
        grid: the grid of the fields it reads.
    """

    def __init__(self, grid: GridSpec):
        self._limits = tuple(
            (axis, grid.lo[axis], grid.hi[axis]) for axis in range(3) if axis not in grid.periodic_dims
        )
        self._lattice = _lattice(grid)

    def inside(self, state: Sequence[float]) -> bool:
        """``in_bounds`` of one state, given as three floats."""
        return all(lo <= state[axis] <= hi for axis, lo, hi in self._limits)

    def __call__(self, flat: np.ndarray, states: np.ndarray) -> np.ndarray:
        """(C,) float32 at one in-bounds state, ``states`` (1, 3) float64, of a C-contiguous float32
        field flattened to (Nx * Ny * Ntheta, C)."""
        return _trilinear(flat, *self._lattice, states)[0]


@functools.lru_cache(maxsize=16)
def _lattice(grid: GridSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``_trilinear``'s description of ``grid``: shape, lo, spacings and which axes are periodic."""
    periodic = np.array([axis in grid.periodic_dims for axis in range(3)])
    return np.array(grid.shape), np.array(grid.lo), np.array(grid.spacings()), periodic


@numba.njit(cache=True)
def _trilinear(
    flat: np.ndarray, shape: np.ndarray, lo: np.ndarray, spacings: np.ndarray, periodic: np.ndarray,
    states: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """``interpolate`` of the field ``flat`` (Nx Ny Ntheta, C) at in-bounds ``states`` (N, 3): (N, C)."""
    one = np.float32(1.0)
    out = np.zeros((len(states), flat.shape[1]), dtype=np.float32)
    index = np.empty((3, 2), dtype=np.int64)
    weight = np.empty((3, 2), dtype=np.float32)
    for n in range(len(states)):
        for axis in range(3):
            position = (states[n, axis] - lo[axis]) / spacings[axis]
            lower = np.floor(position)
            if periodic[axis]:
                index[axis, 0] = np.int64(lower) % shape[axis]
                index[axis, 1] = (index[axis, 0] + 1) % shape[axis]
            else:
                lower = min(max(lower, 0.0), shape[axis] - 2.0)
                index[axis, 0] = np.int64(lower)
                index[axis, 1] = index[axis, 0] + 1
            weight[axis, 1] = np.float32(position - lower)
            weight[axis, 0] = one - weight[axis, 1]
        for a in range(2):
            for b in range(2):
                base = (index[0, a] * shape[1] + index[1, b]) * shape[2]
                wab = weight[0, a] * weight[1, b]
                for c in range(2):
                    w = wab * weight[2, c]
                    row = base + index[2, c]
                    for k in range(flat.shape[1]):
                        out[n, k] += w * flat[row, k]
    return out
