"""Disturbed Dubins car for hj_reachability (paper eq. 10; docs/data.md).

State x = (px, py, theta), control omega = (v, w) in a box, disturbance d = (dx, dy, dtheta) in
the product of a disc ||(dx, dy)|| <= dbar_xy and an interval |dtheta| <= dbar_theta. The control
maximises and the disturbance minimises the value. hj_reachability's sets have no product of a
ball and an interval, so the optimal disturbance and the dissipation bounds are written out here.
"""

from __future__ import annotations

import hj_reachability as hj
import jax
import jax.numpy as jnp

from ocr_vn.spec import ControlBox


class DisturbedDubins(hj.dynamics.Dynamics):
    """Dubins dynamics with an adversarial disc x interval disturbance.

    ``dbar_xy`` and ``dbar_theta`` may be traced JAX scalars, so one compiled solve serves every
    environment (hj.solve hashes the dynamics object by identity).

    Args:
        controls: the control box (m/s, rad/s).
        dbar_xy: position disturbance bound (m/s), >= 0.
        dbar_theta: heading disturbance bound (rad/s), >= 0.
    """

    def __init__(self, controls: ControlBox, dbar_xy: jax.Array | float, dbar_theta: jax.Array | float):
        control_space = hj.sets.Box(
            jnp.array([controls.v[0], controls.w[0]]), jnp.array([controls.v[1], controls.w[1]])
        )
        # only the bounding box of the true (disc x interval) set; never used for the optimum
        disturbance_box = hj.sets.Box(
            -jnp.stack([dbar_xy, dbar_xy, dbar_theta]), jnp.stack([dbar_xy, dbar_xy, dbar_theta])
        )
        super().__init__("max", "min", control_space, disturbance_box)
        self.controls = controls
        self.v_range = controls.v
        self.w_range = controls.w
        self.dbar_xy = dbar_xy
        self.dbar_theta = dbar_theta

    def __call__(
        self, state: jax.Array, control: jax.Array, disturbance: jax.Array, time: float
    ) -> jax.Array:
        """x' (3,) for state (3,), control (v, w) and disturbance (dx, dy, dtheta)."""
        del time
        theta = state[2]
        return jnp.array([control[0] * jnp.cos(theta), control[0] * jnp.sin(theta), control[1]]) + disturbance

    def optimal_control_and_disturbance(
        self, state: jax.Array, time: float, grad_value: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """Bang-bang control maximising p . f and the disturbance minimising it.

        The disturbance pushes against the position costate with its full disc, and against
        the heading costate with its full interval.
        """
        del time
        theta = state[2]
        a = grad_value[0] * jnp.cos(theta) + grad_value[1] * jnp.sin(theta)
        v = jnp.where(a >= 0, self.v_range[1], self.v_range[0])
        w = jnp.where(grad_value[2] >= 0, self.w_range[1], self.w_range[0])
        p_xy = grad_value[:2]
        norm = jnp.linalg.norm(p_xy)
        safe_norm = jnp.where(norm > 0, norm, 1.0)
        d_xy = jnp.where(norm > 0, -self.dbar_xy * p_xy / safe_norm, jnp.zeros(2))
        d_theta = -self.dbar_theta * jnp.sign(grad_value[2])
        return jnp.array([v, w]), jnp.concatenate([d_xy, d_theta[None]])

    def partial_max_magnitudes(
        self, state: jax.Array, time: float, value: jax.Array, grad_value_box: hj.sets.Box
    ) -> jax.Array:
        """Bound on |dH/dp_i| (3,): the largest speed each state component can reach."""
        del time, value, grad_value_box
        return jnp.array(self.max_speeds(state[2]))

    def max_speeds(self, theta: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """The largest |x'|, |y'| (m/s), of ``theta``'s shape, and |theta'| (rad/s), a scalar."""
        v_abs = max(abs(self.v_range[0]), abs(self.v_range[1]))
        w_abs = max(abs(self.w_range[0]), abs(self.w_range[1]))
        return (
            v_abs * jnp.abs(jnp.cos(theta)) + self.dbar_xy,
            v_abs * jnp.abs(jnp.sin(theta)) + self.dbar_xy,
            w_abs + self.dbar_theta,
        )

    def costate_hamiltonian(self, theta: jax.Array, p1: jax.Array, p2: jax.Array, p3: jax.Array) -> jax.Array:
        """H(x, p) of docs/data.md in whole-array operations; every argument broadcasts to the result."""
        return costate_hamiltonian(theta, p1, p2, p3, self.controls, self.dbar_xy, self.dbar_theta)


def hamiltonian(
    theta: jax.Array, grad_value: jax.Array, controls: ControlBox, dbar_xy: float, dbar_theta: float
) -> jax.Array:
    """Closed-form H(x, p) of docs/data.md. theta (...,), grad_value (..., 3)."""
    p1, p2, p3 = grad_value[..., 0], grad_value[..., 1], grad_value[..., 2]
    return costate_hamiltonian(theta, p1, p2, p3, controls, dbar_xy, dbar_theta)


def costate_hamiltonian(
    theta: jax.Array,
    p1: jax.Array,
    p2: jax.Array,
    p3: jax.Array,
    controls: ControlBox,
    dbar_xy: jax.Array | float,
    dbar_theta: jax.Array | float,
) -> jax.Array:
    """H of heading ``theta`` and the costate's components (p1, p2, p3), all broadcast together."""
    a = p1 * jnp.cos(theta) + p2 * jnp.sin(theta)
    return (
        jnp.maximum(controls.v[0] * a, controls.v[1] * a)
        + jnp.maximum(controls.w[0] * p3, controls.w[1] * p3)
        - dbar_xy * jnp.hypot(p1, p2)
        - dbar_theta * jnp.abs(p3)
    )
