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
is zero. One kernel (``solve_halfspace_one``, in plain Python floats: a robot's control loop
pays no numpy overhead) solves every instance; the array functions apply it row by row, so a
batch's row is the lone robot's answer. With unit weights b = a / 2 exactly, so the paper
objective's solution is bit for bit the one of the unweighted search.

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
    """The QP's exact solution (eq. 16) over any leading batch shape, each row by ``solve_one_robot``.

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
    if np.ndim(theta) == 0 and np.ndim(omega_nom) == np.ndim(grad) == np.ndim(dbar) == 1:
        # one robot, a control loop's call: the kernel without the batch's arrays around it
        single = [np.asarray(x, dtype=np.float64).tolist() for x in (omega_nom, grad, dbar)]
        if [len(x) for x in single] == [2, 3, 2]:
            lo, hi, costs = _checked(omega_min, omega_max, slack_weight, weights)
            twist, slack = solve_one_robot(single[0], single[1], float(theta), single[2], lo, hi, *costs)
            return np.array(twist), np.array(slack)
    omega_nom, grad = np.asarray(omega_nom, dtype=np.float64), np.asarray(grad, dtype=np.float64)
    theta, dbar = np.asarray(theta, dtype=np.float64), np.asarray(dbar, dtype=np.float64)
    if omega_nom.shape[-1:] != (2,) or grad.shape[-1:] != (3,) or dbar.shape[-1:] != (2,):
        raise ValueError(
            f"expected omega_nom (..., 2), grad (..., 3), dbar (..., 2); got {omega_nom.shape}, "
            f"{grad.shape}, {dbar.shape}"
        )
    lo, hi, costs = _checked(omega_min, omega_max, slack_weight, weights)
    shape = np.broadcast_shapes(omega_nom.shape[:-1], grad.shape[:-1], theta.shape, dbar.shape[:-1])
    omega_nom, grad = np.broadcast_to(omega_nom, shape + (2,)), np.broadcast_to(grad, shape + (3,))
    theta, dbar = np.broadcast_to(theta, shape), np.broadcast_to(dbar, shape + (2,))
    omega, slack = np.empty(shape + (2,)), np.empty(shape)
    for i in np.ndindex(shape):
        twist, slack[i] = solve_one_robot(
            omega_nom[i].tolist(), grad[i].tolist(), float(theta[i]), dbar[i].tolist(), lo, hi, *costs
        )
        omega[i] = twist
    return omega, slack


def constraint_one(grad: list[float], theta: float, dbar: list[float]) -> tuple[float, float, float]:
    """a (a_v, a_w) and c of eq. 16's constraint a . omega - c >= -s, in plain Python floats.

    a . omega is dV/dt along the disturbance-free dynamics (eq. 10) and c the most a disturbance
    within dbar can take from it.
    """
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
    control-barrier-function condition), each row by ``solve_halfspace_one``. omega_nom and a
    (..., 2), c (...), weights as there; returns (omega, slack).
    """
    omega_nom, a = np.asarray(omega_nom, dtype=np.float64), np.asarray(a, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    a, c, omega_nom = np.broadcast_arrays(a, c[..., None], omega_nom)
    lo, hi, costs = _checked(omega_min, omega_max, slack_weight, weights)
    omega, slack = np.empty(omega_nom.shape), np.empty(omega_nom.shape[:-1])
    for i in np.ndindex(slack.shape):
        a0, a1 = a[i].tolist()
        twist, slack[i] = solve_halfspace_one(omega_nom[i].tolist(), a0, a1, float(c[i][0]), lo, hi, *costs)
        omega[i] = twist
    return omega, slack


def tie_break_nominal(
    omega_nom: np.ndarray,
    grad: np.ndarray,
    theta: np.ndarray,
    dbar: np.ndarray,
    side: np.ndarray,
    turn_rate: float,
    opposed_angle: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``tie_break_one`` over any leading batch shape: the nominal twists given a turn where they
    drive nearly head-on into the constraint.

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
    omega_nom = np.asarray(omega_nom, dtype=np.float64)
    shape = omega_nom.shape[:-1]
    grad = np.broadcast_to(np.asarray(grad, dtype=np.float64), shape + (3,))
    dbar = np.broadcast_to(np.asarray(dbar, dtype=np.float64), shape + (2,))
    theta = np.broadcast_to(np.asarray(theta, dtype=np.float64), shape)
    side = np.broadcast_to(np.asarray(side, dtype=np.float64), shape)
    if np.any(np.abs(side) != 1):
        raise ValueError(f"side must be +1 (left) or -1 (right), got {np.unique(side).tolist()}")
    turned, fires = np.empty(omega_nom.shape), np.empty(shape, dtype=bool)
    for i in np.ndindex(shape):
        twist, fires[i] = tie_break_one(
            omega_nom[i].tolist(), grad[i].tolist(), float(theta[i]), dbar[i].tolist(), int(side[i]),
            turn_rate, opposed_angle,
        )  # fmt: skip
        turned[i] = twist
    return turned, fires


def tie_break_one(
    omega_nom: list[float],
    grad: list[float],
    theta: float,
    dbar: list[float],
    side: int,
    turn_rate: float,
    opposed_angle: float,
) -> tuple[tuple[float, float], bool]:
    """The nominal twist given a turn where it drives nearly head-on into the constraint, for one
    robot in plain floats (arguments as ``tie_break_nominal``'s, checked there).

    Where the nominal violates eq. 16's constraint (a . omega_nom < c) and its planar motion
    sign(v_nom) (cos theta_r, sin theta_r) lies within ``opposed_angle`` of -(g1, g2), the turn
    rate asked for becomes ``side * max(|w_nom|, turn_rate)``; elsewhere the nominal is unchanged.
    Solving the same QP for this nominal picks another safe twist, one that turns, instead of
    the brake to a standstill that is a stable equilibrium of the minimum-deviation QP (Reis,
    Aguiar and Tabuada 2021): the constraint, and so safety, is untouched.

    Returns:
        ((v, w) to solve for, whether it was changed).
    """
    v, w = omega_nom
    a0, a1, c = constraint_one(grad, theta, dbar)
    planar = math.hypot(grad[0], grad[1])
    opposed = v != 0 and planar > 0 and math.copysign(1.0, v) * a0 <= -math.cos(opposed_angle) * planar
    fires = opposed and a0 * v + a1 * w < c
    return (v, side * max(abs(w), turn_rate) if fires else w), bool(fires)


def check_weights(weights: tuple[float, float] | np.ndarray | None) -> tuple[float, float]:
    """(k_v, k_w) as floats ((1, 1) for None), or a ValueError naming the bad ones."""
    if weights is None:
        return (1.0, 1.0)
    # a tuple (how the filter passes them) skips the conversion to an array
    k = tuple(map(float, weights)) if isinstance(weights, tuple) else tuple(map(float, np.ravel(weights)))
    if len(k) != 2 or not all(math.isfinite(x) and x > 0 for x in k):
        raise ValueError(f"weights must be two finite positive costs (k_v, k_w), got {list(k)}")
    return k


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
    """eq. 16's QP for one robot in plain Python floats, its arguments already checked (lo <= hi,
    slack_weight > 0, ``check_weights``'s weights): ((v, w), slack)."""
    return solve_halfspace_one(omega_nom, *constraint_one(grad, theta, dbar), lo, hi, slack_weight, weights)


def solve_halfspace_one(
    omega_nom: list[float],
    a0: float,
    a1: float,
    c: float,
    lo: list[float],
    hi: list[float],
    slack_weight: float,
    weights: tuple[float, float],
) -> tuple[tuple[float, float], float]:
    """The one kernel of every QP here: the constraint a . omega - c >= -s for one robot, in plain
    floats (the module docstring's search over mu): ((v, w), slack)."""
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


def _checked(omega_min, omega_max, slack_weight, weights) -> tuple[list[float], list[float], tuple]:
    """The box as float lists and (slack_weight, weights) as floats, or a ValueError naming the bad one."""
    if np.shape(omega_min) != (2,) or np.shape(omega_max) != (2,):
        raise ValueError(f"the control box must be two (2,) arrays, got {omega_min} and {omega_max}")
    lo = omega_min.tolist() if isinstance(omega_min, np.ndarray) else [float(v) for v in omega_min]
    hi = omega_max.tolist() if isinstance(omega_max, np.ndarray) else [float(v) for v in omega_max]
    if lo[0] > hi[0] or lo[1] > hi[1]:
        raise ValueError(f"the control box must have min <= max, got {lo} and {hi}")
    if not slack_weight > 0:
        raise ValueError(f"slack_weight must be positive, got {slack_weight}")
    return lo, hi, (float(slack_weight), check_weights(weights))
