"""The binomial conformal bound of paper Theorem 1 (eq. 11) and the calibration level delta.

With N scores s_i = V_psi(x_i) - V(x_i), a violation rate eps and a confidence beta, the number of
outliers is k = max {k >= 0 : sum_{i<=k} C(N, i) eps^i (1 - eps)^(N - i) <= beta}, and delta is
the (N - k)-th smallest score: then P(V_psi - V > delta) <= eps with probability >= 1 - beta.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import binom


def _check(eps: float, beta: float) -> None:
    for name, value in (("eps", eps), ("beta", beta)):
        if not 0 < value < 1:
            raise ValueError(f"{name} must lie in (0, 1), got {value}")


def smallest_sample_size(eps: float, beta: float) -> int:
    """The smallest N for which k = 0 qualifies: (1 - eps)^N <= beta."""
    _check(eps, beta)
    n = math.ceil(math.log(beta) / math.log1p(-eps))
    # guard the rounding of the logarithms at the boundary
    while n > 1 and (n - 1) * math.log1p(-eps) <= math.log(beta):
        n -= 1
    while n * math.log1p(-eps) > math.log(beta):
        n += 1
    return n


def outlier_count(num_points: int, eps: float, beta: float) -> int:
    """k of eq. 11, by bisection on the binomial log-CDF (exact to float64 for N up to 1e9 and beyond).

    Raises:
        ValueError: when no k >= 0 qualifies, naming the smallest N that would.
    """
    _check(eps, beta)
    if isinstance(num_points, bool) or int(num_points) != num_points or num_points < 1:
        raise ValueError(f"the number of calibration points N must be a positive integer, got {num_points}")
    n, log_beta = int(num_points), math.log(beta)

    def qualifies(k: int) -> bool:
        return binom.logcdf(k, n, eps) <= log_beta

    if not qualifies(0):
        raise ValueError(
            f"N = {n} calibration points are too few for eps = {eps}, beta = {beta}: no outlier count "
            f"qualifies; use at least N = {smallest_sample_size(eps, beta)}"
        )
    lo, hi = 0, n  # qualifies(lo) holds; the CDF at n is 1 > beta
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if qualifies(mid) else (lo, mid)
    return lo


def calibration_level(scores: np.ndarray, outliers: int) -> float:
    """delta: the (N - k)-th smallest of N scores (1-based), ties included."""
    scores = np.asarray(scores).ravel()
    n = len(scores)
    if not 0 <= outliers < n:
        raise ValueError(f"the outlier count must lie in [0, N = {n}), got {outliers}")
    return float(np.partition(scores, n - outliers - 1)[n - outliers - 1])
