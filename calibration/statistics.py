"""The calibration statistics of SPEC section 7 and the held-out check of what each guarantees.

Theorem 1 (paper eq. 11) holds for any statistic s of i.i.d. points: with k its outlier count for
N points, the (N - k)-th smallest s is a level delta with P(s > delta) <= eps, with probability at
least 1 - beta over the draw. The filter acts where V_psi <= delta (eq. 15), so each statistic
bounds a different failure of that test:

- ``paper``: s = V_psi - V over all points (eq. 12).
- ``clipped``: s = min(V_psi, c) - min(V, c): over-estimates above c (where the filter never
  acts) do not count.
- ``joint``: s = V_psi where V <= 0, minus infinity elsewhere: bounds P(V <= 0 and V_psi > delta).
- ``conditional``: s = V_psi over the unsafe points only (N = their number): bounds
  P(V_psi > delta | V <= 0), the fraction of unsafe states the filter would let pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.conformal import calibration_level, outlier_count
from ocr_vn.spec import SCORES
from ocr_vn.utils import wilson_interval

GUARANTEES = {
    "paper": "P(V_psi - V > delta) <= eps: the network over-estimates V by more than delta on at most "
    "a fraction eps of the points.",
    "clipped": "P(min(V_psi, c) - min(V, c) > delta) <= eps: the same for values clipped at c, which "
    "ignores over-estimates where both exceed c and the filter never acts.",
    "joint": "P(V <= 0 and V_psi > delta) <= eps: at most a fraction eps of all points are unsafe and "
    "still pass the filter's test V_psi > delta.",
    "conditional": "P(V_psi > delta | V <= 0) <= eps: at most a fraction eps of the unsafe points pass "
    "the filter's test V_psi > delta.",
}


def statistic(name: str, predicted: np.ndarray, true: np.ndarray, clip: float = 1.0) -> np.ndarray:
    """The samples of statistic ``name`` (larger is worse), float64 (N,) or (N_unsafe,) m.

    Args:
        predicted, true: (N,) V_psi and V at the same points, m.
        clip: c of the ``clipped`` statistic, m.
    """
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    if name == "paper":
        return predicted - true
    if name == "clipped":
        return np.minimum(predicted, clip) - np.minimum(true, clip)
    if name == "joint":
        return np.where(true <= 0, predicted, -np.inf)
    if name == "conditional":
        return predicted[true <= 0]
    raise ValueError(f"calibration score {name!r} not found; available: {SCORES}")


def violated(
    name: str, predicted: np.ndarray, true: np.ndarray, delta: float, clip: float = 1.0
) -> np.ndarray:
    """Whether each point is an instance of the event statistic ``name`` bounds at level ``delta``.

    For ``conditional`` the result covers the unsafe points only (its own population).
    """
    return statistic(name, predicted, true, clip) > delta


@dataclass(frozen=True)
class Level:
    """One statistic at one eps: its sample size N, outlier count k and level delta (m)."""

    eps: float
    num_points: int
    k: int
    delta: float


def levels(samples: np.ndarray, eps: list[float], beta: float) -> list[Level]:
    """Theorem 1's level for each eps, with k for this statistic's own N.

    Raises:
        ValueError: N too small for some (eps, beta), naming the smallest N that would do.
    """
    n = len(samples)
    found = []
    for e in eps:
        k = outlier_count(n, e, beta)
        found.append(Level(e, n, k, calibration_level(samples, k)))
    return found


@dataclass(frozen=True)
class HeldOutCheck:
    """The observed frequency of a guaranteed event on points not used for calibration."""

    eps: float
    delta: float
    events: int
    points: int

    @property
    def rate(self) -> float:
        return self.events / self.points if self.points else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        """95 % Wilson interval of the rate."""
        return wilson_interval(self.events, self.points)


def held_out_check(
    name: str, predicted: np.ndarray, true: np.ndarray, level: Level, clip: float = 1.0
) -> HeldOutCheck:
    """How often the event that ``level`` bounds happens on held-out points (rate next to eps)."""
    events = violated(name, predicted, true, level.delta, clip)
    return HeldOutCheck(level.eps, level.delta, int(events.sum()), len(events))
