"""Backward reachable tube solves with hj_reachability (docs/data.md).

One ``BRTSolver`` compiles the solve once for a grid, control box and solver setting; the
disturbance bounds are traced arguments, so every environment reuses that compile. The default
accuracy ("medium") runs ``data.axis_solve``, hj_reachability's scheme in the grid's own layout
(the same values to round-off, bit for bit where XLA fuses alike, in about half the time); the
others run ``hj.solve``.
"""

from __future__ import annotations

from dataclasses import dataclass

import hj_reachability as hj
import jax
import jax.numpy as jnp
import numpy as np

from data import axis_solve
from data.dynamics import DisturbedDubins
from data.environments import Environment
from data.failure import signed_distance
from data.settings import GridSpec, SolverSpec
from ocr_vn.spec import ControlBox


@dataclass(frozen=True)
class Solution:
    """A solved value grid and how far it was from converged.

    Attributes:
        value: (Nx, Ny, Ntheta) float32, V(x, -T) in m; V <= 0 is unsafe.
        residual_max_abs_change: max |V(-T) - V(-(T - window))| over the grid (m).
        residual_sign_change_fraction: fraction of nodes whose sign of V changed over the window.
    """

    value: np.ndarray
    residual_max_abs_change: float
    residual_sign_change_fraction: float


def make_hj_grid(spec: GridSpec) -> hj.Grid:
    """The hj_reachability grid of ``spec``."""
    domain = hj.sets.Box(jnp.array(spec.lo), jnp.array(spec.hi))
    return hj.Grid.from_lattice_parameters_and_boundary_conditions(
        domain, spec.shape, periodic_dims=spec.periodic_dims
    )


class BRTSolver:
    """Solves V for environments on one grid.

    Args:
        grid: the state grid.
        controls: the control box.
        solver: accuracy, horizon T and convergence window.
        robot_radius: radius of the robot's disc (m), for the failure function.
        fused: at ``accuracy="medium"``, each step in whole-array operations (``axis_solve.solve``):
            several times faster, within a few mm of ``hj.solve`` but not bit for bit.
    """

    def __init__(
        self,
        grid: GridSpec,
        controls: ControlBox,
        solver: SolverSpec,
        robot_radius: float,
        fused: bool = False,
    ):
        self.grid_spec = grid
        self.robot_radius = robot_radius
        self._positions = grid.states()[..., :2]
        in_layout = solver.accuracy == "medium"
        if fused and not in_layout:
            raise ValueError(f"a fused solve runs accuracy 'medium' only, got {solver.accuracy!r}")
        self._grid = axis_solve.AxisGrid.of(make_hj_grid(grid)) if in_layout else make_hj_grid(grid)
        settings = hj.SolverSettings.with_accuracy(
            solver.accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube
        )
        self._times = jnp.array([0.0, -(solver.horizon - solver.convergence_window), -solver.horizon])

        # the grid and the times are arguments, not captured constants: embedded as constants they
        # made the compiled solve about 5 % slower than hj.solve's own compile (bench_generate.py)
        def solve(
            failure_values: jax.Array, dbar: jax.Array, hj_grid: hj.Grid, times: jax.Array
        ) -> tuple[jax.Array, jax.Array]:
            dynamics = DisturbedDubins(controls, dbar[0], dbar[1])
            if in_layout:
                values = axis_solve.solve(settings, dynamics, hj_grid, times, failure_values, fused)
            else:
                values = hj.solve(settings, dynamics, hj_grid, times, failure_values, progress_bar=False)
            return values[-1], values[-2]

        self._solve = jax.jit(solve)

    def failure_values(self, environment: Environment) -> np.ndarray:
        """l on the grid (Nx, Ny, Ntheta) float32, in m (independent of theta)."""
        l_xy = signed_distance(self._positions[:, :, 0], environment.obstacles, self.robot_radius)
        return np.broadcast_to(l_xy[..., None], self.grid_spec.shape).astype(np.float32)

    def solve(self, environment: Environment) -> Solution:
        """V(x, -T) of ``environment`` with its residual change over the convergence window."""
        failure = jnp.asarray(self.failure_values(environment))
        dbar = jnp.asarray(environment.disturbance_bound, dtype=jnp.float32)
        final, earlier = self._solve(failure, dbar, self._grid, self._times)
        final, earlier = np.asarray(final, dtype=np.float32), np.asarray(earlier, dtype=np.float32)
        return Solution(
            value=final,
            residual_max_abs_change=float(np.max(np.abs(final - earlier))),
            residual_sign_change_fraction=float(np.mean((final > 0) != (earlier > 0))),
        )
