"""The Hamiltonian of the disturbed Dubins car (docs/data.md) against brute force."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from data.dynamics import DisturbedDubins, hamiltonian
from ocr_vn.spec import ControlBox

CONTROLS = ControlBox()


def brute_force_hamiltonian(theta: float, p: np.ndarray, dbar_xy: float, dbar_theta: float) -> float:
    """max over a lattice of controls of min over sampled disturbances of p . f(x, u, d)."""
    v, w = np.meshgrid(np.linspace(*CONTROLS.v, 41), np.linspace(*CONTROLS.w, 41), indexing="ij")
    control_term = (p[0] * np.cos(theta) + p[1] * np.sin(theta)) * v + p[2] * w
    angle = np.linspace(-np.pi, np.pi, 3600, endpoint=False)
    radius = np.linspace(0.0, 1.0, 11)[:, None]
    dx, dy = (radius * dbar_xy * np.cos(angle)).ravel(), (radius * dbar_xy * np.sin(angle)).ravel()
    dtheta = np.linspace(-dbar_theta, dbar_theta, 21)
    disturbance_term = (p[0] * dx + p[1] * dy).min() + (p[2] * dtheta).min()
    return float(control_term.max() + disturbance_term)


@pytest.mark.parametrize("dbar", [(0.0, 0.0), (0.7, 0.0), (0.0, 1.5), (1.0, 2.0)])
def test_hamiltonian_matches_brute_force(dbar: tuple[float, float]) -> None:
    rng = np.random.default_rng(0)
    dynamics = DisturbedDubins(CONTROLS, jnp.float32(dbar[0]), jnp.float32(dbar[1]))
    for _ in range(25):
        theta = rng.uniform(-np.pi, np.pi)
        p = rng.normal(size=3)
        state = jnp.array([rng.uniform(-5, 5), rng.uniform(-5, 5), theta])
        expected = brute_force_hamiltonian(theta, p, *dbar)
        from_class = float(dynamics.hamiltonian(state, 0.0, 0.0, jnp.asarray(p, dtype=jnp.float32)))
        closed_form = float(hamiltonian(jnp.asarray(theta), jnp.asarray(p), CONTROLS, *dbar))
        # the sampled disc misses the exact minimiser by at most 1 - cos(pi / 3600) of dbar|p|
        assert from_class == pytest.approx(expected, abs=1e-4 * (1 + np.abs(p).sum()))
        assert closed_form == pytest.approx(expected, abs=1e-4 * (1 + np.abs(p).sum()))


def test_optimal_disturbance_stays_in_disc_times_interval() -> None:
    dynamics = DisturbedDubins(CONTROLS, jnp.float32(0.8), jnp.float32(1.2))
    grads = jax.random.normal(jax.random.PRNGKey(1), (100, 3))
    for grad in list(grads) + [jnp.zeros(3)]:
        control, disturbance = dynamics.optimal_control_and_disturbance(jnp.array([0.0, 0.0, 0.3]), 0.0, grad)
        assert CONTROLS.v[0] <= control[0] <= CONTROLS.v[1]
        assert CONTROLS.w[0] <= control[1] <= CONTROLS.w[1]
        assert float(jnp.linalg.norm(disturbance[:2])) <= 0.8 + 1e-6
        assert abs(float(disturbance[2])) <= 1.2 + 1e-6
