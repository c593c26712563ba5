"""The least-restrictive safety QP of paper eq. 16, solved exactly (docs/export.md).

The problem, in plain text::

    min over omega = (v, w) in [omega_min, omega_max], s >= 0:
        k_v (v - v_nom)^2 + k_w (w - w_nom)^2 + lambda s^2
    s.t.  a . omega - c >= -s,   a = (g1 cos theta_r + g2 sin theta_r, g3),
                                 c = dbar_xy ||(g1, g2)|| + dbar_theta |g3|

The paper's objective is k_v = k_w = 1 (``weights=None``). For a multiplier mu >= 0 of the
constraint, the minimiser over the box is omega(mu) = clip(omega_nom + mu b) with
b_i = a_i / (2 k_i), and s(mu) = mu / (2 lambda). The constraint residual
phi(mu) = a . omega(mu) + s(mu) - c is continuous, piecewise linear and strictly increasing
(slope a_i b_i summed over the free components, plus 1 / (2 lambda)), with at most four kinks
(where a component of omega meets a bound), so its root is found in closed form on the segment
that brackets it. If phi(0) >= 0 the nominal (clipped to the box) is already safe and the slack
is zero. With unit weights b = a / 2 exactly, so the paper objective's solution is bit for bit
the one of the unweighted search.

Why weights: a minimum-deviation QP picks the safe twist closest to the nominal, and in front of
an obstacle that is usually braking, which creates stable equilibria on the safe set's boundary
(Reis, Aguiar and Tabuada 2021, "Control Barrier Function based Quadratic Programs Introduce
Undesirable Asymptotically Stable Equilibria"): the robot stops and waits. k_v > k_w makes a
change of v dearer than one of w, so the filter turns before it brakes. The constraint, and so
safety, is the same for every weight. ``tie_break_nominal`` handles the head-on case that no
weight resolves (dV/dtheta about zero: turning does not help the constraint, so nothing turns).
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
    weights: tuple[float, float] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The QP's exact solution (eq. 16), vectorised over any leading batch shape.

    Args:
        omega_nom: (..., 2) nominal twist (v m/s, w rad/s).
        grad: (..., 3) dV/dx_r at the query state.
        theta: (...) theta_r of the query state (rad).
        dbar: (..., 2) disturbance bound (m/s, rad/s), >= 0.
        omega_min, omega_max: (2,) the control box.
        slack_weight: lambda > 0.
        weights: (k_v, k_w) > 0, the cost of a squared deviation in v ((m/s)^-2) and in w
            ((rad/s)^-2); None is the paper's (1, 1).

    Returns:
        omega (..., 2) the filtered twist and slack (...) >= 0.
    """
    if not slack_weight > 0:
        raise ValueError(f"slack_weight must be positive, got {slack_weight}")
    k = check_weights(weights)
    single = _single_robot(omega_nom, grad, theta, dbar)
    if single is not None:
        # one robot: plain floats avoid numpy's per-call overhead (a control loop's case)
        lo, hi = _floats(omega_min), _floats(omega_max)
        if len(lo) != 2 or len(hi) != 2 or lo[0] > hi[0] or lo[1] > hi[1]:
            raise ValueError(f"the control box must be two (2,) arrays with min <= max, got {lo} and {hi}")
        (v, w), slack = solve_one_robot(*single, lo, hi, float(slack_weight), k)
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
    a, c = constraint(grad, theta, dbar)
    return solve_halfspace_qp(omega_nom, a, c, lo, hi, slack_weight, k)


def constraint(grad: np.ndarray, theta: np.ndarray, dbar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a (..., 2) and c (...) of eq. 16's constraint a . omega - c >= -s.

    a . omega is dV/dt along the disturbance-free dynamics (eq. 10) and c the most a disturbance
    within dbar can take from it.
    """
    a = np.stack([grad[..., 0] * np.cos(theta) + grad[..., 1] * np.sin(theta), grad[..., 2]], axis=-1)
    c = dbar[..., 0] * np.hypot(grad[..., 0], grad[..., 1]) + dbar[..., 1] * np.abs(grad[..., 2])
    return a, c


def constraint_one(grad: list[float], theta: float, dbar: list[float]) -> tuple[float, float, float]:
    """``constraint`` for one robot in plain Python floats: (a_v, a_w, c)."""
    g1, g2, g3 = grad
    return g1 * math.cos(theta) + g2 * math.sin(theta), g3, dbar[0] * math.hypot(g1, g2) + dbar[1] * abs(g3)


def solve_halfspace_qp(
    omega_nom: np.ndarray,
    a: np.ndarray,
    c: np.ndarray,
    omega_min: np.ndarray,
    omega_max: np.ndarray,
    slack_weight: float = 1e3,
    weights: tuple[float, float] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """min k_v (v - v_nom)^2 + k_w (w - w_nom)^2 + lambda s^2 over box, s >= 0: a . omega - c >= -s.

    The general form behind ``solve_filter_qp`` (any one linear constraint, such as a
    control-barrier-function condition). omega_nom and a (..., 2), c (...), weights as there;
    returns (omega, slack).
    """
    omega_nom, a = np.asarray(omega_nom, dtype=np.float64), np.asarray(a, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    lo, hi = np.asarray(omega_min, dtype=np.float64), np.asarray(omega_max, dtype=np.float64)
    a, c, omega_nom = np.broadcast_arrays(a, c[..., None], omega_nom)
    c = c[..., 0]
    b = a / (2 * np.array(check_weights(weights)))  # d omega / d mu where omega is free

    def residual(mu: np.ndarray) -> np.ndarray:
        omega = np.clip(omega_nom[..., None, :] + mu[..., None] * b[..., None, :], lo, hi)
        return np.sum(a[..., None, :] * omega, axis=-1) + mu / (2 * slack_weight) - c[..., None]

    # kinks: mu where omega_nom_i + mu b_i reaches lo_i or hi_i, kept when positive
    with np.errstate(divide="ignore", invalid="ignore"):
        kinks = np.concatenate([(lo - omega_nom) / b, (hi - omega_nom) / b], axis=-1)
    kinks = np.where(np.isfinite(kinks) & (kinks > 0), kinks, np.inf)
    starts = np.sort(np.concatenate([np.zeros(kinks.shape[:-1] + (1,)), kinks], axis=-1), axis=-1)
    ends = np.concatenate([starts[..., 1:], np.full(starts.shape[:-1] + (1,), np.inf)], axis=-1)
    finite_starts = np.where(np.isfinite(starts), starts, 0.0)
    # slope of phi on each segment: a_i b_i for each component free inside it, plus 1 / (2 lambda)
    inside = np.where(np.isfinite(ends), (finite_starts + ends) / 2, finite_starts + 1.0)
    moving = omega_nom[..., None, :] + inside[..., None] * b[..., None, :]
    free = (moving > lo) & (moving < hi)
    slope = np.sum(np.where(free, (a * b)[..., None, :], 0.0), axis=-1) + 1 / (2 * slack_weight)
    phi_start = residual(finite_starts)
    root = finite_starts - phi_start / slope
    bracket = np.isfinite(starts) & (phi_start <= 0) & (root <= ends)
    mu = np.max(np.where(bracket, root, 0.0), axis=-1)
    mu = np.where(residual(np.zeros(c.shape + (1,)))[..., 0] >= 0, 0.0, np.maximum(mu, 0.0))
    omega = np.clip(omega_nom + mu[..., None] * b, lo, hi)
    return omega, mu / (2 * slack_weight)


def tie_break_nominal(
    omega_nom: np.ndarray,
    grad: np.ndarray,
    theta: np.ndarray,
    dbar: np.ndarray,
    side: np.ndarray,
    turn_rate: float,
    opposed_angle: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The nominal twist given a turn where it drives nearly head-on into the constraint.

    Where the nominal violates eq. 16's constraint (a . omega_nom < c) and its planar motion
    sign(v_nom) (cos theta_r, sin theta_r) lies within ``opposed_angle`` of -(g1, g2), the turn
    rate asked for becomes ``side * max(|w_nom|, turn_rate)``; elsewhere the nominal is unchanged.
    Solving the same QP for this nominal picks another safe twist, one that turns, instead of
    the brake to a standstill that is a stable equilibrium of the minimum-deviation QP (Reis,
    Aguiar and Tabuada 2021): the constraint, and so safety, is untouched.

    Args:
        omega_nom: (..., 2) nominal twist (v m/s, w rad/s).
        grad: (..., 3) dV/dx_r.
        theta: (...) theta_r (rad).
        dbar: (..., 2) disturbance bound (m/s, rad/s).
        side: (...) +1 to turn left (w > 0), -1 right; the caller's choice, e.g. the sign of
            dV/dtheta (``grad[..., 2]``) or the free side of the scan.
        turn_rate: rad/s > 0, the least turn rate asked for.
        opposed_angle: rad in [0, pi/2], how far from head-on the nominal may be.

    Returns:
        The nominal to solve for (..., 2), and where it was changed (...) bool.
    """
    if not turn_rate > 0:
        raise ValueError(f"turn_rate must be positive (rad/s), got {turn_rate}")
    if not 0 <= opposed_angle <= math.pi / 2:
        raise ValueError(f"opposed_angle must lie in [0, pi/2] rad, got {opposed_angle}")
    single = _single_robot(omega_nom, grad, theta, dbar)
    if single is not None and np.ndim(side) == 0:
        if abs(side) != 1:
            raise ValueError(f"side must be +1 (left) or -1 (right), got {side}")
        (v, w), grad, theta, (dbar_xy, dbar_theta) = single
        g1, g2, g3 = grad
        a0, planar = g1 * math.cos(theta) + g2 * math.sin(theta), math.hypot(g1, g2)
        opposed = v != 0 and planar > 0 and math.copysign(1.0, v) * a0 <= -math.cos(opposed_angle) * planar
        fires = opposed and a0 * v + g3 * w < dbar_xy * planar + dbar_theta * abs(g3)
        turned = side * max(abs(w), turn_rate) if fires else w
        return np.array([v, turned]), np.array(fires)
    omega_nom = np.asarray(omega_nom, dtype=np.float64)
    grad, dbar = np.asarray(grad, dtype=np.float64), np.asarray(dbar, dtype=np.float64)
    side = np.asarray(side, dtype=np.float64)
    if np.any(np.abs(side) != 1):
        raise ValueError(f"side must be +1 (left) or -1 (right), got {np.unique(side).tolist()}")
    a, c = constraint(grad, np.asarray(theta, dtype=np.float64), dbar)
    planar = np.hypot(grad[..., 0], grad[..., 1])
    v = omega_nom[..., 0]
    # cos of the angle between the nominal's planar motion and (g1, g2): a_0 = (g1, g2) . heading
    opposed = (v != 0) & (np.sign(v) * a[..., 0] <= -math.cos(opposed_angle) * planar) & (planar > 0)
    fires = opposed & (np.sum(a * omega_nom, axis=-1) < c)
    turned = np.where(fires, side * np.maximum(np.abs(omega_nom[..., 1]), turn_rate), omega_nom[..., 1])
    return np.stack([v, turned], axis=-1), fires


def check_weights(weights: tuple[float, float] | np.ndarray | None) -> tuple[float, float]:
    """(k_v, k_w) as floats ((1, 1) for None), or a ValueError naming the bad ones."""
    if weights is None:
        return (1.0, 1.0)
    # a tuple (how the filter passes them) skips the conversion to an array
    k = tuple(map(float, weights)) if isinstance(weights, tuple) else tuple(map(float, np.ravel(weights)))
    if len(k) != 2 or not all(math.isfinite(x) and x > 0 for x in k):
        raise ValueError(f"weights must be two finite positive costs (k_v, k_w), got {list(k)}")
    return k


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


def solve_one_robot(
    omega_nom: list[float],
    grad: list[float],
    theta: float,
    dbar: list[float],
    lo: list[float],
    hi: list[float],
    slack_weight: float,
    weights: tuple[float, float],
) -> tuple[tuple[float, float], float]:
    """``solve_filter_qp`` for one robot in plain Python floats, its arguments already checked
    (lo <= hi, slack_weight > 0, ``check_weights``'s weights): ((v, w), slack), the same bits."""
    a0, a1, c = constraint_one(grad, theta, dbar)
    u0, u1 = omega_nom
    (lo0, lo1), (hi0, hi1) = lo, hi
    v, w = min(max(u0, lo0), hi0), min(max(u1, lo1), hi1)
    if a0 * v + a1 * w >= c:
        return (v, w), 0.0
    b0, b1 = a0 / (2 * weights[0]), a1 / (2 * weights[1])
    kinks = []
    for b, u, low, high in ((b0, u0, lo0, hi0), (b1, u1, lo1, hi1)):
        if b != 0:
            kinks += [k for k in ((low - u) / b, (high - u) / b) if k > 0]
    kinks.sort()
    inverse = 1 / (2 * slack_weight)
    start = 0.0
    for end in (*kinks, math.inf):
        inside = (start + end) / 2 if end < math.inf else start + 1.0
        slope = inverse
        if lo0 < u0 + inside * b0 < hi0:
            slope += a0 * b0
        if lo1 < u1 + inside * b1 < hi1:
            slope += a1 * b1
        v = min(max(u0 + start * b0, lo0), hi0)
        w = min(max(u1 + start * b1, lo1), hi1)
        mu = start - (a0 * v + a1 * w + start * inverse - c) / slope
        if mu <= end:
            return (min(max(u0 + mu * b0, lo0), hi0), min(max(u1 + mu * b1, lo1), hi1)), mu * inverse
        start = end
    raise AssertionError("phi is unbounded above: the last segment always holds the root")
