"""The benchmark's scenes (paper section VI-D, Table V): trial i of a difficulty, the same for everyone.

Trial i of a difficulty is one scene (obstacles, payload, friction), a pure function of (seed,
difficulty, i), shared by every controller and filter, so differences between cells are the
filters' and not the draws'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.arena import sample_obstacles

# paper Table V: payload (kg) and friction ranges, each a union of intervals
DIFFICULTIES: dict[str, dict[str, list[tuple[float, float]]]] = {
    "easy": {"payload": [(0.0, 0.0)], "friction": [(1.0, 1.0)]},
    "medium": {"payload": [(-1.0, 1.0)], "friction": [(0.5, 1.5)]},
    "hard": {"payload": [(-1.0, -0.5), (0.5, 1.0)], "friction": [(0.5, 0.75), (1.25, 1.5)]},
}


@dataclass(frozen=True)
class Condition:
    """One trial's scene: obstacles (n, 3) (cx, cy, r) m, payload (kg) and friction."""

    obstacles: np.ndarray
    payload: float
    friction: float


def _draw(rng: np.random.Generator, intervals: list[tuple[float, float]]) -> float:
    lo, hi = intervals[int(rng.integers(len(intervals)))]
    return float(rng.uniform(lo, hi))


def trial_condition(seed: int, difficulty: str, trial: int) -> Condition:
    """The scene of trial ``trial`` of ``difficulty``: the same for every controller and filter."""
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty {difficulty!r} not found; available: {sorted(DIFFICULTIES)}")
    rng = np.random.default_rng([seed, list(DIFFICULTIES).index(difficulty), trial])
    ranges = DIFFICULTIES[difficulty]
    return Condition(sample_obstacles(rng), _draw(rng, ranges["payload"]), _draw(rng, ranges["friction"]))
