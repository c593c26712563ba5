"""Interpolation of values and central-difference gradients off a grid (docs/data.md)."""

from __future__ import annotations

import numpy as np
import pytest

from data.failure import signed_distance
from data.fields import PointSampler, in_bounds, interpolate, value_and_gradient
from data.settings import GridSpec

GRID = GridSpec(lo=(-5.0, -5.0, -np.pi), hi=(5.0, 5.0, np.pi), shape=(51, 41, 24))


def random_states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-np.pi, np.pi, n)])


def test_interpolation_is_exact_on_a_linear_field() -> None:
    x, y, theta = np.meshgrid(*GRID.coordinate_vectors(), indexing="ij")
    field = (0.3 * x - 1.2 * y + 0.7 * theta + 2.0)[..., None]
    states = random_states(2000)
    # theta stays away from the periodic seam, where a linear field in theta jumps
    states[:, 2] = np.clip(states[:, 2], -np.pi, np.pi - GRID.spacings()[2])
    expected = 0.3 * states[:, 0] - 1.2 * states[:, 1] + 0.7 * states[:, 2] + 2.0
    np.testing.assert_allclose(interpolate(field, GRID, states)[:, 0], expected, atol=1e-5)
    # at the grid nodes, interpolation returns the node values
    nodes = GRID.states()[::7, ::5, ::3].reshape(-1, 3)
    np.testing.assert_allclose(interpolate(field, GRID, nodes)[:, 0], field[::7, ::5, ::3].ravel(), atol=1e-5)


def test_gradient_of_the_failure_function() -> None:
    obstacle = np.array([[0.5, -0.5, 1.0]])
    value = np.broadcast_to(signed_distance(GRID.states()[..., :2], obstacle, 0.3), GRID.shape)
    field = value_and_gradient(value.astype(np.float32), GRID)
    states = random_states(2000, seed=1)
    distance = np.hypot(states[:, 0] - 0.5, states[:, 1] + 0.5)
    states = states[(distance > 1.0) & (np.abs(states[:, :2]).max(axis=1) < 4.8)]  # away from the kink
    out = interpolate(field, GRID, states)
    unit = (states[:, :2] - obstacle[0, :2]) / np.hypot(*(states[:, :2] - obstacle[0, :2]).T)[:, None]
    np.testing.assert_allclose(out[:, 0], signed_distance(states[:, :2], obstacle, 0.3), atol=0.01)
    np.testing.assert_allclose(out[:, 1:3], unit, atol=0.05)
    np.testing.assert_allclose(out[:, 3], 0.0, atol=1e-6)


def test_theta_gradient_wraps_around() -> None:
    theta = GRID.coordinate_vectors()[2]
    value = np.broadcast_to(np.sin(theta), GRID.shape).astype(np.float32)
    field = value_and_gradient(value, GRID)
    states = np.array([[0.0, 0.0, -np.pi], [0.0, 0.0, np.pi - 1e-3], [1.0, 2.0, 3.1], [1.0, 2.0, -3.1]])
    out = interpolate(field, GRID, states)
    spacing = GRID.spacings()[2]
    # central differences of sin shrink the derivative by sin(h) / h, interpolation adds O(h^2)
    np.testing.assert_allclose(out[:, 3], np.cos(states[:, 2]), atol=spacing**2)
    np.testing.assert_allclose(out[:, 0], np.sin(states[:, 2]), atol=spacing**2)


def test_out_of_bounds_states_are_refused() -> None:
    states = np.array([[0.0, 0.0, 10.0], [5.2, 0.0, 0.0]])
    np.testing.assert_array_equal(in_bounds(GRID, states), [True, False])
    field = np.zeros(GRID.shape + (1,), dtype=np.float32)
    with pytest.raises(ValueError, match="outside the grid"):
        interpolate(field, GRID, states)


def _array_interpolate(
    field: np.ndarray, grid: GridSpec, states: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear interpolation as float32 array code: the definition the compiled loop computes;
    and the sum of the corners' |weight * value| (N, C), the scale of its float32 round-off."""
    index, weights = [], []
    for axis in range(3):
        position = (states[:, axis] - grid.lo[axis]) / grid.spacings()[axis]
        lower = np.floor(position)
        if axis not in grid.periodic_dims:
            lower = np.clip(lower, 0, grid.shape[axis] - 2)
        i0 = lower.astype(np.int64) % grid.shape[axis]
        weight = (position - lower).astype(np.float32)
        index.append((i0, (i0 + 1) % grid.shape[axis]))
        weights.append((1 - weight, weight))
    out = np.zeros((len(states), field.shape[-1]), dtype=np.float32)
    magnitude = np.zeros_like(out)
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                w = weights[0][a] * weights[1][b] * weights[2][c]
                term = w[:, None] * field[index[0][a], index[1][b], index[2][c]]
                out += term
                magnitude += np.abs(term)
    return out, magnitude


def test_the_point_sampler_equals_interpolate_bit_for_bit() -> None:
    """One state at a time (the oracle's query): the same bounds as ``in_bounds`` and, inside them,
    the same V and gradient as ``interpolate``, on states past every edge and wrapping in theta
    (exact: both run the one compiled ``_trilinear``, state by state)."""
    rng = np.random.default_rng(5)
    field = rng.normal(size=(*GRID.shape, 4)).astype(np.float32)
    sampler, flat = PointSampler(GRID), field.reshape(-1, 4)
    states = np.stack(
        [rng.uniform(-5.5, 5.5, 400), rng.uniform(-5.5, 5.5, 400), rng.uniform(-10, 10, 400)], -1
    )
    states[:5, 0], states[5:10, 1], states[10, 0] = GRID.hi[0], GRID.lo[1], np.nan
    inside = in_bounds(GRID, states)
    assert 100 < inside.sum() < 390
    for state, expected in zip(states, inside, strict=True):
        assert sampler.inside(state.tolist()) == expected
        if expected:
            assert np.array_equal(sampler(flat, state[None]), interpolate(field, GRID, state[None])[0])


def test_interpolation_equals_the_float32_formula() -> None:
    """The compiled loop is the float32 trilinear formula, every corner's weight and sum, to
    float32 round-off (8 ulp of the corners' summed |weight * value|, a few 1e-7 here; a wrong
    corner, weight or wrap moves the values by O(1)), on states that reach every edge and wrap in
    theta."""
    rng = np.random.default_rng(4)
    field = rng.normal(size=(*GRID.shape, 4)).astype(np.float32)
    states = np.stack(
        [rng.uniform(GRID.lo[i], GRID.hi[i], 5000) for i in (0, 1)] + [rng.uniform(-10.0, 10.0, 5000)],
        axis=-1,
    )
    states[:50, 0], states[50:100, 1], states[100:150, 2] = GRID.hi[0], GRID.lo[1], np.pi
    out = interpolate(field, GRID, states.reshape(50, 100, 3))
    assert out.shape == (50, 100, 4) and out.dtype == np.float32
    expected, magnitude = _array_interpolate(field, GRID, states)
    error = np.abs(out.reshape(-1, 4).astype(np.float64) - expected)
    assert np.all(error <= 8 * np.finfo(np.float32).eps * magnitude), error.max()
