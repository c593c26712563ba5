"""Non-negative least squares, argmin ||A x - b||_2 over x >= 0, compiled with numba.

The Go1 trot's stance forces are such a problem (``sim.robots.go1.trot``): A is (6 + 4n, 4n) for n = 2
or 4 stance feet, the weighted wrench rows above a 1e-2 identity that keeps the columns independent.
``nnls`` is the Lawson-Hanson active-set method (Lawson and Hanson, "Solving Least Squares Problems",
1974, ch. 23), the one ``scipy.optimize.nnls`` wraps, written so that other jitted code can call it.

The least squares on the passive set P (the columns allowed to be positive) go through the Gram
matrix G = A^T A, formed once per call, and the Cholesky factor L of G[P, P]: a column entering P adds
one row to L, columns leaving it refactor the rows after the first that left. The normal equations
square A's condition number, so the final solution takes one step of iterative refinement on the
residual b - A_P x computed from A itself (the corrected semi-normal equations): on 2000 random
stance problems it agreed with scipy's QR-based routine within 5e-12 of the largest entry (3e-11
without the step). Speed: ``bench/bench_nnls.py``.
"""

from __future__ import annotations

import numba
import numpy as np

EPS = float(np.finfo(np.float64).eps)
# the states of a column: in the zero set Z, in the passive set P, or in Z but passed over until x
# next changes (its dual was positive but it could not enter, numerically)
_ZERO, _PASSIVE, _SKIPPED = 0, 1, 2
# the loops below fill and copy arrays entry by entry: slice assignments double numba's compile
# time (4 s against 2 s on the 2-core machine)


@numba.njit(cache=True)
def _gram(lhs: np.ndarray, rhs: np.ndarray, gram: np.ndarray, lhs_rhs: np.ndarray) -> None:
    """gram (n, n) = A^T A and lhs_rhs (n,) = A^T b, by rank-one updates along A's contiguous rows,
    skipping A's zero entries (most of the regulariser's rows). Exactly symmetric: entries (p, q)
    and (q, p) add the same products in the same order."""
    m, n = lhs.shape
    for p in range(n):
        lhs_rhs[p] = 0.0
        for q in range(n):
            gram[p, q] = 0.0
    for i in range(m):
        row = lhs[i]
        for p in range(n):
            value = row[p]
            if value == 0.0:
                continue
            lhs_rhs[p] += value * rhs[i]
            target = gram[p]
            for q in range(n):
                target[q] += value * row[q]


@numba.njit(cache=True)
def _append_column(gram: np.ndarray, chol: np.ndarray, order: np.ndarray, k: int, t: int) -> bool:
    """Row k of the Cholesky factor ``chol`` (n, n) of G[P, P], lower triangular in the order of
    P = ``order[:k]``, for column t entering as the (k+1)-th: L[:k, :k] l = G[P, t], then the pivot
    sqrt(G[t, t] - l . l). Returns False, with L[:k, :k] as it was, where the column is numerically a
    combination of those in P."""
    pivot = gram[t, t]
    for q in range(k):
        s = gram[order[q], t]
        for r in range(q):
            s -= chol[q, r] * chol[k, r]
        value = s / chol[q, q]
        chol[k, q] = value
        pivot -= value * value
    if not pivot > 16.0 * (k + 1) * EPS * gram[t, t]:
        return False
    chol[k, k] = np.sqrt(pivot)
    return True


@numba.njit(cache=True)
def _refactor(gram: np.ndarray, chol: np.ndarray, order: np.ndarray, start: int, k: int) -> bool:
    """Rows ``start`` to k - 1 of the Cholesky factor of G[P, P], P = ``order[:k]`` (the rows above
    depend only on the columns above, which have not changed). Returns False where a pivot is not
    positive."""
    for j in range(start, k):
        if not _append_column(gram, chol, order, j, order[j]):
            return False
    return True


@numba.njit(cache=True)
def _forward_substitute(chol: np.ndarray, start: int, k: int, vector: np.ndarray) -> None:
    """Solves L y = v in place for y[start:k], L = ``chol[:k, :k]``, with y[:start] already solved."""
    for q in range(start, k):
        s = vector[q]
        for r in range(q):
            s -= chol[q, r] * vector[r]
        vector[q] = s / chol[q, q]


@numba.njit(cache=True)
def _back_substitute(chol: np.ndarray, k: int, vector: np.ndarray, solution: np.ndarray) -> None:
    """Solves L^T z = y for z = ``solution[:k]``, y = ``vector[:k]`` (the same array or not),
    L = ``chol[:k, :k]``."""
    for q in range(k - 1, -1, -1):
        s = vector[q]
        for r in range(q + 1, k):
            s -= chol[r, q] * solution[r]
        solution[q] = s / chol[q, q]


@numba.njit(cache=True)
def _refine(
    lhs: np.ndarray,
    rhs: np.ndarray,
    chol: np.ndarray,
    order: np.ndarray,
    k: int,
    x: np.ndarray,
    correction: np.ndarray,
    residual: np.ndarray,
) -> None:
    """One step of iterative refinement of x on P = ``order[:k]`` from A itself:
    x[P] += (L L^T)^-1 A_P^T (b - A_P x[P]), clipped at zero (a step can only take an entry below
    zero by rounding). ``correction`` (n,) and ``residual`` (m,) are scratch space."""
    m = lhs.shape[0]
    for i in range(m):
        s = rhs[i]
        for q in range(k):
            p = order[q]
            s -= lhs[i, p] * x[p]
        residual[i] = s
    for q in range(k):
        p = order[q]
        s = 0.0
        for i in range(m):
            s += lhs[i, p] * residual[i]
        correction[q] = s
    _forward_substitute(chol, 0, k, correction)
    _back_substitute(chol, k, correction, correction)
    for q in range(k):
        p = order[q]
        x[p] = max(x[p] + correction[q], 0.0)


@numba.njit(cache=True)
def nnls(lhs: np.ndarray, rhs: np.ndarray, out: np.ndarray, max_iterations: int) -> int:
    """Writes argmin ||lhs x - rhs||_2 over x >= 0 into ``out`` (n,) and returns the iteration count.

    Args:
        lhs: (m, n) float64, C-contiguous, finite; of any rank (a column numerically dependent on
            the passive ones is not let in).
        rhs: (m,) float64, finite.
        out: (n,) float64, overwritten with the solution.
        max_iterations: the most least-squares solves allowed (one per column entering the passive
            set, one per step back towards feasibility; scipy's routine needs a limit one higher
            where x is not zero, and defaults to 3 n).

    Returns:
        The number of least-squares solves made, or -1 if the solution needed more than
        ``max_iterations``, or if rounding made the passive columns dependent (``out`` then holds
        the last iterate: x >= 0, not optimal).
    """
    m, n = lhs.shape
    if rhs.shape[0] != m:
        raise ValueError("nnls: rhs must have as many entries as lhs has rows")
    if out.shape[0] != n:
        raise ValueError("nnls: out must have as many entries as lhs has columns")
    work = np.empty(2 * n * n + 5 * n + m)
    gram = work[: n * n].reshape((n, n))
    chol = work[n * n : 2 * n * n].reshape((n, n))
    vectors = work[2 * n * n : 2 * n * n + 5 * n].reshape((5, n))
    lhs_rhs, dual, forward, z, trial = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4]
    residual = work[2 * n * n + 5 * n :]
    states = np.zeros(2 * n, dtype=np.int64)
    state = states[:n]
    order = states[n:]  # order[:k]: the passive set, in the order its columns entered
    x = out
    for j in range(n):
        x[j] = 0.0

    _gram(lhs, rhs, gram, lhs_rhs)
    column_norm = 0.0
    for p in range(n):
        column_norm = max(column_norm, gram[p, p])
    rhs_norm = 0.0
    for i in range(m):
        rhs_norm += rhs[i] * rhs[i]
    # the dual w = A^T (b - A x) is zero on P at the solution; entries within rounding of zero,
    # about eps m ||a_j|| ||b||, are not taken as positive
    tolerance = 16.0 * max(m, n) * EPS * np.sqrt(column_norm * rhs_norm)
    for j in range(n):
        dual[j] = lhs_rhs[j]

    k = 0
    iterations = 0
    while True:
        t = -1
        best = tolerance
        for j in range(n):
            if state[j] == _ZERO and dual[j] > best:
                best = dual[j]
                t = j
        if t < 0:
            break
        if iterations >= max_iterations:
            return -1
        if not _append_column(gram, chol, order, k, t):
            state[t] = _SKIPPED
            continue
        iterations += 1
        order[k] = t
        forward[k] = lhs_rhs[t]
        _forward_substitute(chol, k, k + 1, forward)
        k += 1
        _back_substitute(chol, k, forward, z)
        if not z[k - 1] > 0.0:
            # in exact arithmetic a column with a positive dual enters with a positive value
            k -= 1
            state[t] = _SKIPPED
            continue
        state[t] = _PASSIVE
        # while z leaves the feasible set: step from x towards z up to the first bound met, and drop
        # the columns that reach zero
        while True:
            alpha = 2.0
            leaving = -1
            for q in range(k):
                if z[q] <= 0.0:
                    p = order[q]
                    ratio = x[p] / (x[p] - z[q])
                    if ratio < alpha:
                        alpha = ratio
                        leaving = q
            if leaving < 0:
                break
            if iterations >= max_iterations:
                return -1
            iterations += 1
            for q in range(k):
                p = order[q]
                trial[q] = x[p] + alpha * (z[q] - x[p])
            kept = 0
            first = k
            for q in range(k):
                p = order[q]
                if q == leaving or trial[q] <= 0.0:
                    x[p] = 0.0
                    state[p] = _ZERO
                    first = min(first, q)
                else:
                    x[p] = trial[q]
                    order[kept] = p
                    kept += 1
            k = kept
            # a subset of independent columns is independent: this fails only by rounding
            if not _refactor(gram, chol, order, first, k):
                return -1
            for q in range(first, k):
                forward[q] = lhs_rhs[order[q]]
            _forward_substitute(chol, first, k, forward)
            _back_substitute(chol, k, forward, z)
        for j in range(n):
            dual[j] = lhs_rhs[j]
        for q in range(k):
            p = order[q]
            x[p] = z[q]
            value = z[q]
            row = gram[p]
            for j in range(n):
                dual[j] -= row[j] * value
        for j in range(n):
            if state[j] == _SKIPPED:
                state[j] = _ZERO
    _refine(lhs, rhs, chol, order, k, x, trial, residual)
    return iterations
