"""hj_reachability's medium-accuracy solve with the grid kept in its own layout (docs/data.md).

``hj.solve`` evaluates each axis's upwind stencil under vmaps over the other axes, and the
per-node Hamiltonian under nested vmaps that batch the last grid axis outermost. XLA then
transposes every (..., 3) gradient into theta-major order for its batched dot products; on a CPU
those copies are most of a solve. Here the ENO2 stencil slices along each axis (``AxisGrid``) and
the per-node functions are vmapped first axis outermost, so no array changes layout.

The arithmetic is hj_reachability's own, operation for operation: its boundary conditions, ENO2,
Lax-Friedrichs numerical Hamiltonian with global dissipation, CFL step and second-order TVD
Runge-Kutta integrator, with our dynamics' ``hamiltonian`` and ``partial_max_magnitudes``.
XLA's CPU backend fuses a multiply and an add into one FMA only within one kernel, so the values
also depend on how the graph is fused: on the CPU this was written on they are ``hj.solve``'s bit
for bit, and ``tests/test_solve.py`` checks them against ``hj.solve`` on the data and oracle grids
to round-off (which ENO2's stencil choices amplify to millimetres in a few cells). Only
``accuracy="medium"`` (ENO2 with TVD-RK2) takes this path; the other accuracies run ``hj.solve``.

``solve(..., fused=True)``, the oracle's solve, goes one step further: no per-node map at all, each
axis's gradients kept as grid-shaped arrays and H in closed form. It is the same scheme, about 5x
faster on a CPU, and rounds differently (within a few mm of ``hj.solve`` after a whole solve).
"""

from __future__ import annotations

from collections.abc import Callable

import hj_reachability as hj
import jax
import jax.numpy as jnp
from flax import struct
from hj_reachability import boundary_conditions
from hj_reachability.artificial_dissipation import global_lax_friedrichs
from hj_reachability.finite_differences import upwind_first
from hj_reachability.time_integration import (
    lax_friedrichs_numerical_hamiltonian,
    second_order_total_variation_diminishing_runge_kutta,
)
from jax import lax

_ENO2_WEIGHTS = upwind_first._diff_coefficients(2)  # (3 substencils, 2 first differences)


def _slice(x: jax.Array, start: int, stop: int, axis: int) -> jax.Array:
    return lax.slice_in_dim(x, start, stop, axis=axis)


def _pad(x: jax.Array, axis: int, periodic: bool, width: int) -> jax.Array:
    """hj's ``periodic`` or ``extrapolate_away_from_zero`` boundary, ``width`` nodes each side of ``axis``."""
    n = x.shape[axis]
    if periodic:
        return jnp.concatenate([_slice(x, n - width, n, axis), x, _slice(x, 0, width, axis)], axis=axis)
    shape = [1] * x.ndim
    shape[axis] = width
    first, second = _slice(x, 0, 1, axis), _slice(x, 1, 2, axis)
    last, before_last = _slice(x, n - 1, n, axis), _slice(x, n - 2, n - 1, axis)
    low = first - jnp.sign(first) * jnp.abs(second - first) * jnp.arange(-width, 0).reshape(shape)
    high = last + jnp.sign(last) * jnp.abs(last - before_last) * jnp.arange(1, width + 1).reshape(shape)
    return jnp.concatenate([low, x, high], axis=axis)


def eno2(values: jax.Array, spacing: jax.Array, axis: int, periodic: bool) -> tuple[jax.Array, jax.Array]:
    """(left, right) second-order ENO derivatives of ``values`` along ``axis``, each of its shape."""
    padded = _pad(values, axis, periodic, 2)
    m = padded.shape[axis]
    diffs = (_slice(padded, 1, m, axis) - _slice(padded, 0, m - 1, axis)) / spacing
    length = diffs.shape[axis]  # n + 3

    def correlate(a: jax.Array, weights) -> jax.Array:
        size = a.shape[axis]
        return sum(_slice(a, i, size - len(weights) + i + 1, axis) * w for i, w in enumerate(weights))

    substencils = [
        correlate(_slice(diffs, i, length - 2 + i, axis), weights) for i, weights in enumerate(_ENO2_WEIGHTS)
    ]
    jumps = jnp.abs(_slice(diffs, 1, length, axis) - _slice(diffs, 0, length - 1, axis))
    smoother_right = _slice(jumps, 1, length - 1, axis) < _slice(jumps, 0, length - 2, axis)  # n + 1
    left = jnp.select([_slice(smoother_right, 0, length - 3, axis) == 0], [substencils[0]], substencils[1])
    right = jnp.select([_slice(smoother_right, 1, length - 2, axis) == 0], [substencils[1]], substencils[2])
    return left, right


@struct.dataclass
class AxisGrid(hj.Grid):
    """An ``hj.Grid`` whose ENO2 gradients slice along each axis instead of vmapping over the others."""

    @classmethod
    def of(cls, grid: hj.Grid) -> AxisGrid:
        return cls(grid.states, grid.domain, grid.coordinate_vectors, grid.spacings, grid.boundary_conditions)

    def upwind_grad_values(self, upwind_scheme: Callable, values: jax.Array) -> tuple[jax.Array, jax.Array]:
        if upwind_scheme is not upwind_first.ENO2:
            raise ValueError(f"AxisGrid computes ENO2 gradients only, got {upwind_scheme}")
        conditions = zip(self.spacings, self.boundary_conditions, strict=True)
        pairs = [
            eno2(values, spacing, axis, condition is boundary_conditions.periodic)
            for axis, (spacing, condition) in enumerate(conditions)
        ]
        return jnp.stack([left for left, _ in pairs], -1), jnp.stack([right for _, right in pairs], -1)


def _over_nodes(fun: Callable, ndim: int) -> Callable:
    """``fun`` of one node mapped over the leading ``ndim`` axes of every argument, first axis outermost."""
    for _ in range(ndim):
        fun = jax.vmap(fun)
    return fun


def _euler_step(settings, dynamics, grid, time, values, time_step=None, max_time_step=None):
    """hj's forward Euler step: the step size from the CFL bound unless ``time_step`` is given."""
    direction = jnp.sign(max_time_step) if time_step is None else jnp.sign(time_step)

    def signed_hamiltonian(*args):
        return direction * dynamics.hamiltonian(*args)

    left, right = grid.upwind_grad_values(settings.upwind_scheme, values)
    dissipation = settings.artificial_dissipation_scheme(
        dynamics.partial_max_magnitudes, grid.states, time, values, left, right
    )

    def numerical_hamiltonian(state, value, left, right, dissipation):
        return lax_friedrichs_numerical_hamiltonian(
            signed_hamiltonian, state, time, value, left, right, dissipation
        )

    hamiltonian = _over_nodes(numerical_hamiltonian, grid.ndim)(grid.states, values, left, right, dissipation)
    dvalues_dt = -settings.hamiltonian_postprocessor(direction * hamiltonian)
    if time_step is None:
        bound = 1 / jnp.max(jnp.sum(dissipation / jnp.array(grid.spacings), -1))
        time_step = direction * jnp.minimum(settings.CFL_number * bound, jnp.abs(max_time_step))
    return time + time_step, values + time_step * dvalues_dt


def _fused_euler_step(settings, dynamics, grid, time, values, time_step=None, max_time_step=None):
    """``_euler_step``'s scheme in whole-array operations: each axis's gradients stay a grid-shaped
    array and H is ``dynamics.costate_hamiltonian``'s closed form, with no per-node map."""
    direction = jnp.sign(max_time_step) if time_step is None else jnp.sign(time_step)
    conditions = zip(grid.spacings, grid.boundary_conditions, strict=True)
    sides = [
        eno2(values, spacing, axis, condition is boundary_conditions.periodic)
        for axis, (spacing, condition) in enumerate(conditions)
    ]
    theta = grid.coordinate_vectors[2]  # broadcasts over the last grid axis
    speeds = dynamics.max_speeds(theta)  # global Lax-Friedrichs: the coefficients depend on theta only
    hamiltonian = dynamics.costate_hamiltonian(theta, *[(left + right) / 2 for left, right in sides])
    dissipation = sum(speed * (right - left) for speed, (left, right) in zip(speeds, sides, strict=True)) / 2
    dvalues_dt = -settings.hamiltonian_postprocessor(direction * (direction * hamiltonian - dissipation))
    if time_step is None:
        rates = [speed / spacing for speed, spacing in zip(speeds, grid.spacings, strict=True)]
        bound = 1 / jnp.max(sum(rates))
        time_step = direction * jnp.minimum(settings.CFL_number * bound, jnp.abs(max_time_step))
    return time + time_step, values + time_step * dvalues_dt


def _tvd_rk2(euler_step, settings, dynamics, grid, time, values, target_time):
    """hj's second-order total-variation-diminishing Runge-Kutta step towards ``target_time``."""
    time_1, values_1 = euler_step(settings, dynamics, grid, time, values, max_time_step=target_time - time)
    _, values_2 = euler_step(settings, dynamics, grid, time_1, values_1, time_1 - time)
    return time_1, settings.value_postprocessor(time_1, (values + values_2) / 2)


def solve(
    settings: hj.SolverSettings,
    dynamics: hj.Dynamics,
    grid: AxisGrid,
    times: jax.Array,
    initial_values: jax.Array,
    fused: bool = False,
) -> jax.Array:
    """``hj.solve`` (without a progress bar): the values (len(times), *grid.shape) at ``times``.

    ``fused`` computes each step in whole-array operations (``DisturbedDubins`` on a 3-D grid
    only): several times faster, the same scheme, but XLA fuses it differently and so rounds
    differently, by up to a few mm after a whole solve (``tests/test_solve.py``).
    """
    if settings.time_integrator is not second_order_total_variation_diminishing_runge_kutta:
        raise ValueError(f"the axis-layout solve runs TVD-RK2 only, got {settings.time_integrator}")
    if fused and (
        settings.upwind_scheme is not upwind_first.ENO2
        or settings.artificial_dissipation_scheme is not global_lax_friedrichs
    ):
        raise ValueError(
            "the fused solve runs ENO2 with global Lax-Friedrichs only, got "
            f"{settings.upwind_scheme} with {settings.artificial_dissipation_scheme}"
        )
    euler_step = _fused_euler_step if fused else _euler_step

    def advance(carry, target_time):
        time, values = carry
        values = lax.while_loop(
            lambda state: jnp.abs(target_time - state[0]) > 0,
            lambda state: _tvd_rk2(euler_step, settings, dynamics, grid, state[0], state[1], target_time),
            (time, values),
        )[1]
        return (target_time, values), values

    later = lax.scan(advance, (times[0], initial_values), times[1:])[1]
    return jnp.concatenate([initial_values[None], later])
