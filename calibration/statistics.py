"""The calibration statistics (docs/calibration.md), the uncertainty of their levels, and the test check.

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

The points are i.i.d. given the calibration environments, which are themselves a finite sample;
``bootstrap_levels`` resamples whole environments to show how far delta moves with them, and
``held_out_check`` measures each event on environments that calibration never read, with an
interval from resampling those environments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.conformal import calibration_level, outlier_count
from ocr_vn.spec import SCORES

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


def members(name: str, true: np.ndarray) -> np.ndarray:
    """(N,) bool: which points belong to statistic ``name``'s population (the unsafe ones for
    ``conditional``, all others for the rest)."""
    if name not in SCORES:
        raise ValueError(f"calibration score {name!r} not found; available: {SCORES}")
    true = np.asarray(true)
    return true <= 0 if name == "conditional" else np.ones(true.shape, dtype=bool)


def statistic(name: str, predicted: np.ndarray, true: np.ndarray, clip: float = 1.0) -> np.ndarray:
    """The samples of statistic ``name`` (larger is worse), float64, one per member point, m.

    Args:
        predicted, true: (N,) V_psi and V at the same points, m.
        clip: c of the ``clipped`` statistic, m.
    """
    keep = members(name, true)
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    if name == "paper":
        return predicted - true
    if name == "clipped":
        return np.minimum(predicted, clip) - np.minimum(true, clip)
    if name == "joint":
        return np.where(true <= 0, predicted, -np.inf)
    return predicted[keep]


def violated(
    name: str, predicted: np.ndarray, true: np.ndarray, delta: float, clip: float = 1.0
) -> np.ndarray:
    """Whether each member point is an instance of the event statistic ``name`` bounds at ``delta``."""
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


def _environment_weights(environments: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """(reps, M) how often each of the M environments is drawn when M are drawn with replacement."""
    m = len(environments)
    return np.random.default_rng(seed).multinomial(m, np.full(m, 1 / m), size=reps)


def _positions(labels: np.ndarray, environments: np.ndarray) -> np.ndarray:
    """Each label's position in ``environments`` (every label must be one of them)."""
    order = np.argsort(environments)
    found = order[np.searchsorted(environments, labels, sorter=order)]
    if not np.array_equal(environments[found], labels):
        raise ValueError("a point's environment is not among the environments resampled")
    return found


def bootstrap_levels(
    samples: np.ndarray,
    labels: np.ndarray,
    environments: np.ndarray,
    eps: list[float],
    beta: float,
    reps: int = 1000,
    seed: int = 0,
) -> np.ndarray:
    """Theorem 1's delta recomputed on ``reps`` resamples of whole environments.

    Each resample draws M environments with replacement from the M ``environments`` and takes
    every sample of each drawn environment as often as it was drawn; N and k are those of the
    resample. This is the uncertainty of delta that comes from the calibration environments
    being a finite sample (the points within them held fixed).

    Args:
        samples: (N,) the statistic's samples (may hold -inf).
        labels: (N,) the environment of each sample.
        environments: (M,) every calibration environment, those without samples included.

    Returns:
        (reps, len(eps)) deltas in m; NaN where a resample is too small for (eps, beta).
    """
    samples, labels = np.asarray(samples, np.float64), np.asarray(labels)
    environments = np.asarray(environments)
    order = np.argsort(-samples, kind="stable")  # largest first: delta is the (k + 1)-th largest
    ranked, ranked_environment = samples[order], _positions(labels[order], environments)
    weights = _environment_weights(environments, reps, seed)
    deltas = np.full((reps, len(eps)), np.nan)
    for r in range(reps):
        covered = np.cumsum(weights[r][ranked_environment])  # ranks up to each ranked sample
        if len(covered) == 0:
            continue
        for j, e in enumerate(eps):
            try:
                k = outlier_count(int(covered[-1]), e, beta)
            except ValueError:  # this resample holds too few samples for (eps, beta)
                continue
            deltas[r, j] = ranked[np.searchsorted(covered, k + 1)]
    return deltas


def percentile_interval(values: np.ndarray, coverage: float) -> tuple[float, float]:
    """The central ``coverage`` percentile interval of bootstrap ``values`` (NaN ones dropped).

    Infinite values count as values (a resample may put delta at minus infinity).
    """
    values = np.asarray(values, np.float64)
    values = values[~np.isnan(values)]
    if len(values) == 0:
        return (float("nan"), float("nan"))
    tail = 50 * (1 - coverage)
    lo, hi = np.percentile(values, [tail, 100 - tail], method="inverted_cdf")
    return (float(lo), float(hi))


@dataclass(frozen=True)
class HeldOutCheck:
    """How often a guaranteed event happens on the test split, at a calibrated level.

    Attributes:
        events, points: instances of the event and member points (the unsafe ones for
            ``conditional``), summed over the test environments.
        environments: test environments; ``environments_with_events`` of them hold an event.
        interval: 95 % percentile interval of the rate over resamples of whole test environments.
            With events in few environments (say below 5) it understates the uncertainty.
    """

    eps: float
    delta: float
    events: int
    points: int
    environments: int
    environments_with_events: int
    interval: tuple[float, float]

    @property
    def rate(self) -> float:
        return self.events / self.points if self.points else float("nan")


def held_out_check(
    name: str,
    predicted: np.ndarray,
    true: np.ndarray,
    labels: np.ndarray,
    environments: np.ndarray,
    level: Level,
    clip: float = 1.0,
    reps: int = 2000,
    seed: int = 0,
) -> HeldOutCheck:
    """The event that ``level`` bounds, counted on test points (rate next to eps).

    Args:
        predicted, true, labels: (N,) V_psi, V and the environment of each test point.
        environments: (M,) every test environment.
    """
    keep = members(name, true)
    events = violated(name, predicted, true, level.delta, clip)
    position = _positions(np.asarray(labels)[keep], np.asarray(environments))
    per_events = np.bincount(position, weights=events, minlength=len(environments))
    per_points = np.bincount(position, minlength=len(environments))
    weights = _environment_weights(np.asarray(environments), reps, seed)
    points = weights @ per_points
    rates = np.divide(weights @ per_events, points, out=np.full(reps, np.nan), where=points > 0)
    return HeldOutCheck(
        eps=level.eps,
        delta=level.delta,
        events=int(events.sum()),
        points=int(keep.sum()),
        environments=len(environments),
        environments_with_events=int(np.count_nonzero(per_events)),
        interval=percentile_interval(rates, 0.95),
    )
