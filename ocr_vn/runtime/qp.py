"""The least-restrictive safety QP of paper eq. 16, solved exactly (SPEC section 9).

    min over omega = (v, w) in [omega_min, omega_max], s >= 0:  ||omega - omega_nom||^2 + lambda s^2
    s.t.  a . omega - c >= -s,   a = (g1 cos theta_r + g2 sin theta_r, g3),
                                 c = dbar_xy ||(g1, g2)|| + dbar_theta |g3|

For a multiplier mu >= 0 of the constraint, the minimiser over the box is
omega(mu) = clip(omega_nom + mu a / 2) and s(mu) = mu / (2 lambda). The constraint residual
phi(mu) = a . omega(mu) + s(mu) - c is continuous, piecewise linear and strictly increasing,
with at most four kinks (where a component of omega meets a bound), so its root is found in
closed form on the segment that brackets it. If phi(0) >= 0 the nominal (clipped to the box) is
already safe and the slack is zero.
"""

from __future__ import annotations

import math

import numpy as np


def solve_filter_qp(
    omega_nom: np.ndarray,
    grad: np.ndarray,
    theta: np.ndarray,
    dbar: np.ndarray,
    omega_min: np.ndarray,
    omega_max: np.ndarray,
    slack_weight: float = 1e3,
) -> tuple[np.ndarray, np.ndarray]:
    """The QP's exact solution, vectorised over any leading batch shape.

    Args:
        omega_nom: (..., 2) nominal twist (v m/s, w rad/s).
        grad: (..., 3) dV/dx_r at the query state.
        theta: (...) theta_r of the query state (rad).
        dbar: (..., 2) disturbance bound (m/s, rad/s), >= 0.
        omega_min, omega_max: (2,) the control box.
        slack_weight: lambda > 0.

    Returns:
        omega (..., 2) the filtered twist and slack (...) >= 0.
    """
    if not slack_weight > 0:
        raise ValueError(f"slack_weight must be positive, got {slack_weight}")
    single = _single_robot(omega_nom, grad, theta, dbar)
    if single is not None:
        # one robot: plain floats avoid numpy's per-call overhead (a control loop's case)
        lo, hi = _floats(omega_min), _floats(omega_max)
        if len(lo) != 2 or len(hi) != 2 or lo[0] > hi[0] or lo[1] > hi[1]:
            raise ValueError(f"the control box must be two (2,) arrays with min <= max, got {lo} and {hi}")
        (v, w), slack = _solve_one(*single, lo, hi, float(slack_weight))
        return np.array([v, w]), np.array(slack)
    omega_nom, grad = np.asarray(omega_nom, dtype=np.float64), np.asarray(grad, dtype=np.float64)
    theta, dbar = np.asarray(theta, dtype=np.float64), np.asarray(dbar, dtype=np.float64)
    lo, hi = np.asarray(omega_min, dtype=np.float64), np.asarray(omega_max, dtype=np.float64)
    if omega_nom.shape[-1:] != (2,) or grad.shape[-1:] != (3,) or dbar.shape[-1:] != (2,):
        raise ValueError(
            f"expected omega_nom (..., 2), grad (..., 3), dbar (..., 2); got {omega_nom.shape}, "
            f"{grad.shape}, {dbar.shape}"
        )
    if lo.shape != (2,) or hi.shape != (2,) or np.any(lo > hi):
        raise ValueError(f"the control box must be two (2,) arrays with min <= max, got {lo} and {hi}")
    a = np.stack([grad[..., 0] * np.cos(theta) + grad[..., 1] * np.sin(theta), grad[..., 2]], axis=-1)
    c = dbar[..., 0] * np.hypot(grad[..., 0], grad[..., 1]) + dbar[..., 1] * np.abs(grad[..., 2])
    return solve_halfspace_qp(omega_nom, a, c, lo, hi, slack_weight)


def solve_halfspace_qp(
    omega_nom: np.ndarray,
    a: np.ndarray,
    c: np.ndarray,
    omega_min: np.ndarray,
    omega_max: np.ndarray,
    slack_weight: float = 1e3,
) -> tuple[np.ndarray, np.ndarray]:
    """min ||omega - omega_nom||^2 + lambda s^2 over the box and s >= 0, s.t. a . omega - c >= -s.

    The general form behind ``solve_filter_qp`` (any one linear constraint, such as a
    control-barrier-function condition). omega_nom and a (..., 2), c (...); returns (omega, slack).
    """
    omega_nom, a = np.asarray(omega_nom, dtype=np.float64), np.asarray(a, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    lo, hi = np.asarray(omega_min, dtype=np.float64), np.asarray(omega_max, dtype=np.float64)
    a, c, omega_nom = np.broadcast_arrays(a, c[..., None], omega_nom)
    c = c[..., 0]

    def residual(mu: np.ndarray) -> np.ndarray:
        omega = np.clip(omega_nom[..., None, :] + mu[..., None] * a[..., None, :] / 2, lo, hi)
        return np.sum(a[..., None, :] * omega, axis=-1) + mu / (2 * slack_weight) - c[..., None]

    # kinks: mu where omega_nom_i + mu a_i / 2 reaches lo_i or hi_i, kept when positive
    with np.errstate(divide="ignore", invalid="ignore"):
        kinks = np.concatenate([2 * (lo - omega_nom) / a, 2 * (hi - omega_nom) / a], axis=-1)
    kinks = np.where(np.isfinite(kinks) & (kinks > 0), kinks, np.inf)
    starts = np.sort(np.concatenate([np.zeros(kinks.shape[:-1] + (1,)), kinks], axis=-1), axis=-1)
    ends = np.concatenate([starts[..., 1:], np.full(starts.shape[:-1] + (1,), np.inf)], axis=-1)
    finite_starts = np.where(np.isfinite(starts), starts, 0.0)
    # slope of phi on each segment: a_i^2 / 2 for each component free inside it, plus 1 / (2 lambda)
    inside = np.where(np.isfinite(ends), (finite_starts + ends) / 2, finite_starts + 1.0)
    moving = omega_nom[..., None, :] + inside[..., None] * a[..., None, :] / 2
    free = (moving > lo) & (moving < hi)
    slope = np.sum(np.where(free, a[..., None, :] ** 2 / 2, 0.0), axis=-1) + 1 / (2 * slack_weight)
    phi_start = residual(finite_starts)
    root = finite_starts - phi_start / slope
    bracket = np.isfinite(starts) & (phi_start <= 0) & (root <= ends)
    mu = np.max(np.where(bracket, root, 0.0), axis=-1)
    mu = np.where(residual(np.zeros(c.shape + (1,)))[..., 0] >= 0, 0.0, np.maximum(mu, 0.0))
    omega = np.clip(omega_nom + mu[..., None] * a / 2, lo, hi)
    return omega, mu / (2 * slack_weight)


def _floats(values) -> list[float]:
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


def _single_robot(omega_nom, grad, theta, dbar) -> tuple | None:
    """The arguments as plain floats when they describe one robot, else None (the batch path)."""
    # a batch never takes the conversion to lists, which would cost it a copy
    if np.ndim(theta) != 0 or np.ndim(omega_nom) != 1:
        return None
    omega_nom, grad, dbar = _floats(omega_nom), _floats(grad), _floats(dbar)
    if len(omega_nom) != 2 or len(grad) != 3 or len(dbar) != 2:
        return None
    return omega_nom, grad, float(theta), dbar


def _solve_one(
    omega_nom: list[float],
    grad: list[float],
    theta: float,
    dbar: list[float],
    lo: list[float],
    hi: list[float],
    slack_weight: float,
) -> tuple[tuple[float, float], float]:
    """The same solution for one robot in plain Python floats."""
    g1, g2, g3 = grad
    a0, a1 = g1 * math.cos(theta) + g2 * math.sin(theta), g3
    c = dbar[0] * math.hypot(g1, g2) + dbar[1] * abs(g3)
    u0, u1 = omega_nom
    (lo0, lo1), (hi0, hi1) = lo, hi
    v, w = min(max(u0, lo0), hi0), min(max(u1, lo1), hi1)
    if a0 * v + a1 * w >= c:
        return (v, w), 0.0
    kinks = []
    for a, u, low, high in ((a0, u0, lo0, hi0), (a1, u1, lo1, hi1)):
        if a != 0:
            kinks += [k for k in (2 * (low - u) / a, 2 * (high - u) / a) if k > 0]
    kinks.sort()
    inverse = 1 / (2 * slack_weight)
    start = 0.0
    for end in (*kinks, math.inf):
        inside = (start + end) / 2 if end < math.inf else start + 1.0
        slope = inverse
        if lo0 < u0 + inside * a0 / 2 < hi0:
            slope += a0 * a0 / 2
        if lo1 < u1 + inside * a1 / 2 < hi1:
            slope += a1 * a1 / 2
        v = min(max(u0 + start * a0 / 2, lo0), hi0)
        w = min(max(u1 + start * a1 / 2, lo1), hi1)
        mu = start - (a0 * v + a1 * w + start * inverse - c) / slope
        if mu <= end:
            return (min(max(u0 + mu * a0 / 2, lo0), hi0), min(max(u1 + mu * a1 / 2, lo1), hi1)), mu * inverse
        start = end
    raise AssertionError("phi is unbounded above: the last segment always holds the root")
