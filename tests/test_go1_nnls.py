"""The compiled Lawson-Hanson NNLS (``sim.robots.go1.nnls``) on the Go1 trot's stance-force problems:
scipy's solution, the optimality (KKT) conditions, the two trivial cases, the iteration limit, and
calls from inside other jitted code."""

from __future__ import annotations

import importlib.util

import numba
import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from sim.robots.go1.model import FOOT_RADIUS, STAND_HEIGHT
from sim.robots.go1.nnls import nnls
from sim.robots.go1.trot import HIP_OFFSETS, PAIR_A, PAIR_B, TROT

MASS = 12.0  # kg, about the Go1's
WEIGHTS = np.sqrt([1.0, 1.0, 1.0, 20.0, 20.0, 10.0])  # the controller's wrench weights (force, torque)


def stance_problem(
    rng: np.random.Generator, legs: tuple[int, ...], mu: float = TROT.mu, lift: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """(A (6 + 4n, 4n), b (6 + 4n,)) as ``Go1Controller`` builds them for the stance ``legs``: four
    friction-pyramid edges per foot, the weighted net force and torque about the centre of mass
    above a 1e-2 identity; feet up to 12 cm from their hips, the wrench of a trunk of ``MASS`` kg
    held at ``lift`` g plus a random push."""
    n = len(legs)
    edges = np.array([[mu, 0.0, 1.0], [-mu, 0.0, 1.0], [0.0, mu, 1.0], [0.0, -mu, 1.0]]).T
    lhs = np.zeros((6 + 4 * n, 4 * n))
    lhs[:3] = np.tile(edges, n) * WEIGHTS[:3, None]
    lhs[6:] = 1e-2 * np.eye(4 * n)
    com = np.array([0.0, 0.0, STAND_HEIGHT]) + rng.normal(0.0, [0.02, 0.02, 0.01])
    for k, leg in enumerate(legs):
        foot = np.array([*HIP_OFFSETS[leg], FOOT_RADIUS]) + rng.uniform(-1.0, 1.0, 3) * [0.12, 0.12, 0.01]
        arm = foot - com
        # column j: (foot - com) x edge_j, the edge's torque about the centre of mass
        lhs[3:6, 4 * k : 4 * k + 4] = np.cross(arm, edges.T).T * WEIGHTS[3:, None]
    force = MASS * np.array([rng.normal(0.0, 2.0), rng.normal(0.0, 2.0), lift * 9.81 + rng.normal(0.0, 2.0)])
    torque = rng.normal(0.0, [4.0, 4.0, 2.0])
    rhs = np.zeros(6 + 4 * n)
    rhs[:6] = WEIGHTS * np.concatenate([force, torque])
    return lhs, rhs


def problems(count: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` stance problems, alternating a trot's pair and all four feet, a tenth of them with
    little lift (most forces at zero)."""
    rng = np.random.default_rng(seed)
    stances = (PAIR_A, (0, 1, 2, 3), PAIR_B, (0, 1, 2, 3))
    return [
        stance_problem(rng, stances[i % 4], lift=0.1 if i % 10 == 9 else 1.0, mu=rng.uniform(0.3, 1.0))
        for i in range(count)
    ]


def solve(lhs: np.ndarray, rhs: np.ndarray, max_iterations: int = 200) -> tuple[np.ndarray, int]:
    out = np.full(lhs.shape[1], np.nan)
    return out, nnls(lhs, rhs, out, max_iterations)


def test_agrees_with_scipy() -> None:
    sizes, solved = set(), 0
    for lhs, rhs in problems(300):
        x, iterations = solve(lhs, rhs)
        reference, _ = scipy_nnls(lhs, rhs)
        assert iterations >= 0
        assert np.abs(x - reference).max() <= 1e-10 * np.abs(reference).max(), (x, reference)
        sizes.add(lhs.shape)
        solved += bool(reference.any())
    assert sizes == {(14, 8), (22, 16)} and solved > 280


def test_optimality_conditions_hold() -> None:
    bound, free = 0, 0
    for lhs, rhs in problems(300, seed=1):
        x, _ = solve(lhs, rhs)
        gradient = lhs.T @ (lhs @ x - rhs)  # of ||A x - b||^2 / 2
        tolerance = 1e-11 * np.linalg.norm(lhs) * np.linalg.norm(rhs)
        assert np.all(x >= 0.0)
        positive = x > 0.0
        assert np.all(np.abs(gradient[positive]) <= tolerance), gradient[positive]
        assert np.all(gradient[~positive] >= -tolerance), gradient[~positive]
        bound, free = bound + int((~positive).sum()), free + int(positive.sum())
    assert bound > 0.1 * (bound + free) and free > 0.5 * (bound + free)  # both cases are exercised


def test_positive_least_squares_solution_is_returned() -> None:
    rng = np.random.default_rng(2)
    for legs in (PAIR_A, (0, 1, 2, 3)):
        lhs, _ = stance_problem(rng, legs)
        target = rng.uniform(1.0, 20.0, lhs.shape[1])
        rhs = lhs @ target + rng.normal(0.0, 1e-3, lhs.shape[0])
        expected = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        assert np.all(expected > 0.0)
        x, iterations = solve(lhs, rhs)
        assert np.allclose(x, expected, rtol=1e-11, atol=0.0)
        assert iterations >= lhs.shape[1]  # every column entered


def test_pulling_wrench_gives_zero_forces() -> None:
    """A wrench that pulls the trunk up (feet can only push): every column's dual A^T b is negative."""
    rng = np.random.default_rng(3)
    for legs in (PAIR_B, (0, 1, 2, 3)):
        lhs, rhs = stance_problem(rng, legs, lift=-1.0)
        rhs[3:] = 0.0
        assert np.all(lhs.T @ rhs < 0.0)
        for max_iterations in (0, 200):  # nothing to iterate: no limit is passed
            x, iterations = solve(lhs, rhs, max_iterations)
            assert iterations == 0 and np.all(x == 0.0)


def test_too_few_iterations_is_reported() -> None:
    """-1 below the count a solve needs, whether the limit falls on a column entering or on a step
    back (where a column leaves); at the count, the same solution."""
    stepped_back = 0
    for lhs, rhs in problems(40, seed=4):
        x, needed = solve(lhs, rhs)
        if needed < 2:
            continue
        stepped_back += needed > np.count_nonzero(x)
        for max_iterations in (0, 1, needed - 1):
            out, iterations = solve(lhs, rhs, max_iterations)
            assert iterations == -1
            assert np.all(out >= 0.0) and not np.allclose(out, x)
        out, iterations = solve(lhs, rhs, needed)
        assert iterations == needed and np.array_equal(out, x)
    assert stepped_back > 5


@pytest.mark.parametrize("kind", ["tall", "wide", "rank_deficient", "ill_conditioned"])
def test_general_problems_reach_scipys_residual(kind: str) -> None:
    """Beyond the trot's problems: Gaussian A, wide (m < n), with a repeated direction, or with
    columns scaled over six decades; the solution may not be unique, its residual is."""
    rng = np.random.default_rng(6)
    for _ in range(50):
        m, n = (int(rng.integers(4, 12)), 12) if kind == "wide" else (20, 10)
        lhs = rng.normal(size=(m, n))
        if kind == "rank_deficient":
            lhs[:, -1] = lhs[:, 0] + lhs[:, 1]
        if kind == "ill_conditioned":
            lhs *= np.logspace(0, -6, n)
        rhs = rng.normal(size=m)
        x, iterations = solve(lhs, rhs, 1000)
        _, residual = scipy_nnls(lhs, rhs, maxiter=1000)
        assert iterations >= 0 and np.all(x >= 0.0)
        assert np.linalg.norm(lhs @ x - rhs) <= residual + 1e-12 * np.linalg.norm(rhs)


def test_mismatched_shapes_are_refused() -> None:
    lhs, rhs = problems(1)[0]
    with pytest.raises(ValueError, match="rhs"):
        nnls(lhs, rhs[:-1], np.empty(lhs.shape[1]), 200)
    with pytest.raises(ValueError, match="out"):
        nnls(lhs, rhs, np.empty(lhs.shape[1] + 1), 200)


# not cached: numba's cache of a caller does not notice a change to nnls.py, and would keep the old code
@numba.njit
def _solve_all(lhs: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> int:
    """Solves problem i of the stacks lhs (k, m, n), rhs (k, m) into out (k, n); the total iterations."""
    total = 0
    for i in range(lhs.shape[0]):
        iterations = nnls(lhs[i], rhs[i], out[i], 200)
        if iterations < 0:
            return -1
        total += iterations
    return total


def test_callable_from_jitted_code() -> None:
    """Called from another compilation, the same active-set path (iterations) and the same
    solutions to its round-off (1e-12 of the largest force, N; its own error is below 1e-13)."""
    batch = [p for p in problems(40, seed=5) if p[0].shape == (22, 16)]
    lhs, rhs = np.stack([p[0] for p in batch]), np.stack([p[1] for p in batch])
    out = np.empty((len(batch), 16))
    total = _solve_all(lhs, rhs, out)
    singles = [solve(a, b) for a, b in batch]
    assert total == sum(iterations for _, iterations in singles)
    expected = np.stack([x for x, _ in singles])
    scale = np.maximum(1.0, np.abs(expected).max(axis=1, keepdims=True))
    assert np.all(np.abs(out - expected) <= 1e-12 * scale)


@pytest.mark.skipif(importlib.util.find_spec("mujoco_playground") is None, reason="no Go1 model")
def test_agrees_with_scipy_on_the_controllers_own_problems() -> None:
    """The problems a ``Go1Controller`` poses (standing, then a turning trot), one per physics step."""
    from sim.arena import SceneSpec
    from sim.robots.go1 import model as go1
    from sim.robots.go1 import trot
    from sim.robots.go1.model import Go1Scene

    spec = SceneSpec(np.zeros((0, 3)), obstacle_height=go1.OBSTACLE_HEIGHT, start=(0.0, 0.0, 0.0))
    scene = Go1Scene.build(spec)
    dt = float(scene.model.opt.timestep)
    controller, recorded = trot.Go1Controller(scene, dt), []  # one physics step per call
    for i in range(250):
        controller.step(np.array([0.0, 0.0]) if i < 50 else np.array([0.8, 1.0]))
        recorded.append(controller.stance_problem)
    assert {lhs.shape for lhs, _ in recorded} == {(14, 8), (22, 16)}
    for lhs, rhs in recorded[::5]:
        x, iterations = solve(lhs, rhs)
        reference, _ = scipy_nnls(lhs, rhs)
        assert iterations > 0
        assert np.abs(x - reference).max() <= 1e-10 * np.abs(reference).max()
