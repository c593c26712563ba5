"""Invariants of the backward reachable tube solve (docs/data.md) on a small grid."""

from __future__ import annotations

from pathlib import Path

import hj_reachability as hj
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hj_reachability.finite_differences import upwind_first
from omegaconf import OmegaConf

from data.axis_solve import AxisGrid
from data.dynamics import DisturbedDubins
from data.environments import Environment
from data.failure import signed_distance
from data.settings import GridSpec, SolverSpec
from data.solve import BRTSolver, make_hj_grid
from ocr_vn.spec import ControlBox
from sim.filters.grids import ORACLE_GRID

GRID = GridSpec(lo=(-5.0, -5.0, -np.pi), hi=(5.0, 5.0, np.pi), shape=(21, 21, 12))
SOLVER = SolverSpec(accuracy="very_high")
ROBOT_RADIUS = 0.3
OBSTACLES = np.array([[1.0, 0.5, 0.8], [-2.0, -2.5, 0.5], [-1.5, 3.0, 1.0]])


@pytest.fixture(scope="module")
def solver() -> BRTSolver:
    return BRTSolver(GRID, ControlBox(), SOLVER, ROBOT_RADIUS)


def solve(solver: BRTSolver, dbar: tuple[float, float], obstacles: np.ndarray = OBSTACLES) -> np.ndarray:
    return solver.solve(Environment(obstacles, np.array(dbar))).value


def test_failure_values_are_the_signed_distance(solver: BRTSolver) -> None:
    failure = solver.failure_values(Environment(OBSTACLES, np.zeros(2)))
    states = GRID.states()
    expected = signed_distance(states[..., :2], OBSTACLES, ROBOT_RADIUS)
    np.testing.assert_allclose(failure, expected, atol=1e-6)
    # a node at the first obstacle's centre is inside it by r + robot radius
    assert signed_distance(np.array([1.0, 0.5]), OBSTACLES, ROBOT_RADIUS) == pytest.approx(-1.1)


@pytest.mark.parametrize("dbar", [(0.0, 0.0), (0.5, 1.0), (1.0, 2.0)])
def test_value_never_exceeds_failure(solver: BRTSolver, dbar: tuple[float, float]) -> None:
    failure = solver.failure_values(Environment(OBSTACLES, np.zeros(2)))
    assert np.all(solve(solver, dbar) <= failure + 1e-5)


@pytest.mark.parametrize("dbar_theta", [0.0, 1.0, 2.0])
def test_without_position_disturbance_the_robot_can_stop(solver: BRTSolver, dbar_theta: float) -> None:
    failure = solver.failure_values(Environment(OBSTACLES, np.zeros(2)))
    error = np.abs(solve(solver, (0.0, dbar_theta)) - failure)
    # v_min = 0: standing still keeps l, so V = l up to the scheme's dissipation, which is largest
    # on the ridges of l (kinks between obstacles) and stays below one node spacing there
    assert error.mean() < 0.015
    assert error.max() < GRID.spacings()[0]
    # a small position disturbance already moves V far more than that
    assert np.abs(solve(solver, (0.2, dbar_theta)) - failure).mean() > 3 * error.mean()


def test_position_disturbance_erodes_the_safe_set(solver: BRTSolver) -> None:
    single = np.array([[0.0, 0.0, 1.0]])
    failure = solver.failure_values(Environment(single, np.zeros(2)))
    value = solve(solver, (1.0, 0.0), single)
    x, y, theta = GRID.coordinate_vectors()
    i, j = int(np.argmin(np.abs(x - 2.5))), int(np.argmin(np.abs(y)))
    facing_away, facing_obstacle = (
        int(np.argmin(np.abs(theta))),
        int(np.argmin(np.abs(np.abs(theta) - np.pi))),
    )
    # driving away at 2 m/s outruns a 1 m/s push: nothing is lost
    assert value[i, j, facing_away] == pytest.approx(failure[i, j, facing_away], abs=0.1)
    # facing the obstacle, the robot is pushed while it turns round (pi at 2 rad/s)
    assert value[i, j, facing_obstacle] < failure[i, j, facing_obstacle] - 0.5


def test_pure_drift_has_the_analytic_value() -> None:
    # with no control at all, the disturbance pushes straight at the obstacle for T s:
    # V = l - dbar_xy * T wherever that straight push does not reach the centre
    frozen = ControlBox(v=(0.0, 0.0), w=(0.0, 0.0))
    drift_solver = BRTSolver(GRID, frozen, SOLVER, ROBOT_RADIUS)
    single = np.array([[0.0, 0.0, 0.5]])
    value = drift_solver.solve(Environment(single, np.array([0.5, 0.0]))).value
    failure = drift_solver.failure_values(Environment(single, np.zeros(2)))
    distance = np.hypot(*np.meshgrid(*GRID.coordinate_vectors()[:2], indexing="ij"))
    far = (distance > 1.5) & (distance < 4.0)
    error = value[far] - (failure[far] - 0.5 * SOLVER.horizon)
    assert np.max(np.abs(error)) < 0.1


def test_value_is_non_increasing_in_each_disturbance_bound(solver: BRTSolver) -> None:
    base = solve(solver, (0.3, 0.5))
    more_xy = solve(solver, (0.8, 0.5))
    more_theta = solve(solver, (0.3, 1.8))
    assert np.all(more_xy <= base + 1e-4)
    assert np.all(more_theta <= base + 1e-4)
    assert np.mean(more_xy < base - 1e-3) > 0.1  # and the extra disturbance matters


def test_value_is_unsafe_inside_obstacles(solver: BRTSolver) -> None:
    failure = solver.failure_values(Environment(OBSTACLES, np.zeros(2)))
    value = solve(solver, (1.0, 2.0))
    assert np.any(failure < 0)
    assert np.all(value[failure < 0] <= 0)


def test_residual_is_recorded(solver: BRTSolver) -> None:
    solution = solver.solve(Environment(OBSTACLES, np.array([1.0, 2.0])))
    assert solution.value.dtype == np.float32 and solution.value.shape == GRID.shape
    assert solution.residual_max_abs_change > 0
    assert 0 <= solution.residual_sign_change_fraction <= 1


def test_axis_grid_gradients_equal_hj_reachabilitys() -> None:
    """hj_reachability's ENO2 left and right gradients, to float32 round-off: the stencil picks
    compare the same first differences, and a two-term stencil may round a few ulp of the largest
    difference otherwise (an FMA); a wrong stencil, pick or boundary moves them by O(1)."""
    grid = make_hj_grid(GRID)  # x and y extrapolated, theta periodic
    values = jnp.asarray(np.random.default_rng(0).normal(size=GRID.shape).astype(np.float32))
    expected = jax.jit(lambda v, g: g.upwind_grad_values(upwind_first.ENO2, v))(values, grid)
    got = jax.jit(lambda v, g: g.upwind_grad_values(upwind_first.ENO2, v))(values, AxisGrid.of(grid))
    largest_difference = 2 * float(jnp.abs(values).max()) / min(GRID.spacings())  # about 18 per m
    tolerance = 8 * np.finfo(np.float32).eps * largest_difference  # about 2e-5 per m
    for side_expected, side_got in zip(expected, got, strict=True):
        assert side_got.shape == side_expected.shape == (*GRID.shape, 3)
        np.testing.assert_allclose(np.asarray(side_got), np.asarray(side_expected), rtol=0, atol=tolerance)
    with pytest.raises(ValueError, match="ENO2 gradients only"):
        AxisGrid.of(grid).upwind_grad_values(upwind_first.WENO5, values)


def data_grid() -> GridSpec:
    """The data stage's default grid (conf/grid/default.yaml)."""
    conf = OmegaConf.load(Path(__file__).parents[1] / "conf" / "grid" / "default.yaml")
    return GridSpec(tuple(conf.lo), tuple(conf.hi), tuple(conf.shape), tuple(conf.periodic_dims))


@pytest.mark.parametrize("grid", [data_grid(), ORACLE_GRID], ids=["data", "oracle"])
def test_the_default_solve_equals_hj_solve_to_round_off(grid: GridSpec) -> None:
    # the same scheme operation for operation, in another layout, so another XLA program: XLA fuses
    # a multiply and an add into an FMA within a kernel only, and the rounding can differ with the
    # CPU's instructions. ENO2's stencil picks amplify round-off: inputs moved by 1 to 8 float32
    # ulp move hj.solve's own V by up to 3e-3 m in a few cells, 1e-5 m on average. A wrong scheme
    # does much more: a disturbance bound 0.01 off moves V by 1e-3 m to 1e-2 m on average and by
    # 3e-2 m to 7e-2 m at most. Checked on the grids the store and the oracle hold.
    solver = SolverSpec()
    assert solver.accuracy == "medium"
    fast = BRTSolver(grid, ControlBox(), solver, ROBOT_RADIUS)
    settings = hj.SolverSettings.with_accuracy(
        "medium", hamiltonian_postprocessor=hj.solver.backwards_reachable_tube
    )

    @jax.jit
    def reference(failure, dbar, hj_grid, times):  # hj.solve as BRTSolver compiled it
        dynamics = DisturbedDubins(ControlBox(), dbar[0], dbar[1])
        return hj.solve(settings, dynamics, hj_grid, times, failure, progress_bar=False)[-1]

    times = jnp.array([0.0, -(solver.horizon - solver.convergence_window), -solver.horizon])
    rng = np.random.default_rng(1)
    obstacles = np.c_[rng.uniform(-4.0, 4.0, (6, 2)), rng.uniform(0.1, 1.0, 6)]
    for dbar in [(0.0, 0.0), (0.37, 1.3), (1.0, 2.0)]:
        environment = Environment(obstacles, np.array(dbar))
        failure = jnp.asarray(fast.failure_values(environment))
        expected = reference(failure, jnp.asarray(dbar, jnp.float32), make_hj_grid(grid), times)
        got, expected = fast.solve(environment).value, np.asarray(expected)
        assert got.shape == expected.shape == grid.shape and got.dtype == np.float32
        error = np.abs(got - expected)
        assert np.mean(error) < 5e-5 and np.max(error) < 1e-2, (dbar, np.mean(error), np.max(error))
        assert np.mean((got > 0) != (expected > 0)) < 1e-4, dbar


@pytest.mark.parametrize("grid", [data_grid(), ORACLE_GRID], ids=["data", "oracle"])
def test_the_fused_solve_is_hj_solves_scheme_to_millimetres(grid: GridSpec) -> None:
    # the oracle's solve: the same scheme in whole-array operations, rounded as XLA fuses it
    exact = BRTSolver(grid, ControlBox(), SolverSpec(), ROBOT_RADIUS)
    fused = BRTSolver(grid, ControlBox(), SolverSpec(), ROBOT_RADIUS, fused=True)
    rng = np.random.default_rng(2)
    obstacles = np.c_[rng.uniform(-4.0, 4.0, (6, 2)), rng.uniform(0.1, 1.0, 6)]
    for dbar in [(0.0, 0.0), (0.37, 1.3), (1.0, 2.0)]:
        environment = Environment(obstacles, np.array(dbar))
        expected, got = exact.solve(environment), fused.solve(environment)
        assert np.max(np.abs(got.value - expected.value)) < 5e-3, dbar
        assert np.mean((got.value > 0) != (expected.value > 0)) < 1e-4, dbar
        assert got.residual_max_abs_change == pytest.approx(expected.residual_max_abs_change, abs=5e-3)


def test_the_fused_solve_refuses_another_scheme() -> None:
    with pytest.raises(ValueError, match="accuracy 'medium' only, got 'very_high'"):
        BRTSolver(GRID, ControlBox(), SOLVER, ROBOT_RADIUS, fused=True)
