"""Episodes in lockstep: many episodes advance together, one control step at a time.

``lockstep_results`` builds one ``sim.episode.Episode`` per spec and steps them all with the parts
of ``Episode.step``: each episode's ``observe`` (pose estimate, LiDAR, planner), then the
filters' decisions for all of them, then the low-level controllers, then each ``conclude``;
an episode that ends drops out. Where a filter or controller class offers a ``decide_many`` or
``step_many`` (the OCR filters: one batched network query per model; the CBF: one QP call; the
disc trackers: the force law for every robot at once), the whole group goes through it in one
call; everything else is called per robot. Every batched path does, row by row, the
floating-point operations of its per-robot path (the network's queries are batch-invariant,
``ValueFunction.packet``), so each episode's outcome, duration and trajectory equal
``run_episode``'s for the same spec, bit for bit (``tests/test_lockstep.py``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from ocr_vn.runtime import ValueFunction
from sim.episode import Episode, episode_result
from sim.filters.grids import OracleGrids
from sim.types import Decision, EpisodeResult, EpisodeSpec, Observation, Step


def _grouped(items: Sequence, method: str) -> dict[tuple, list[int]]:
    """Indices of ``items`` by class, with the class's batched ``method`` (or None: one by one)."""
    groups: dict[tuple, list[int]] = {}
    for i, item in enumerate(items):
        groups.setdefault((type(item), getattr(type(item), method, None)), []).append(i)
    return groups


def decide(episodes: Sequence[Episode], observed: Sequence[tuple[np.ndarray, Observation]]) -> list[Decision]:
    """Every episode's filter decision for its (nominal, observation), batched by filter class."""
    filters = [e.filter for e in episodes]
    decisions: list[Decision | None] = [None] * len(episodes)
    for (_, many), members in _grouped(filters, "decide_many").items():
        nominals = [observed[i][0] for i in members]
        observations = [observed[i][1] for i in members]
        if many is None:
            pairs = zip(members, nominals, observations, strict=True)
            answers = [Decision(*filters[i](n, o)) for i, n, o in pairs]
        else:
            answers = many([filters[i] for i in members], nominals, observations)
        for i, answer in zip(members, answers, strict=True):
            decisions[i] = answer
    return decisions


def follow(episodes: Sequence[Episode], decisions: Sequence[Decision]) -> None:
    """Every episode's low-level controller follows its decision's twist, batched by controller class."""
    controllers = [e.controller for e in episodes]
    for (_, many), members in _grouped(controllers, "step_many").items():
        if many is None:
            for i in members:
                controllers[i].step(decisions[i].twist)
        else:
            many([controllers[i] for i in members], np.array([decisions[i].twist for i in members]))


def lockstep_results(
    specs: Sequence[EpisodeSpec],
    value_function: ValueFunction | None = None,
    grids: OracleGrids | None = None,
) -> Iterator[tuple[int, EpisodeResult]]:
    """Runs the episodes of ``specs`` in lockstep, yielding (index into ``specs``, result) as each
    ends, so that a caller can write a scene as soon as its last episode is over and keeps no
    finished result it does not want.

    Args:
        specs: the episodes (any mix of scenes, planners, policies and filters).
        value_function, grids: as ``run_episode``'s (one grid cache serves every scene).
    """
    grids = OracleGrids() if grids is None else grids
    episodes: list[Episode | None] = [Episode(spec, value_function, grids) for spec in specs]
    steps: list[list[Step]] = [[] for _ in episodes]
    for i, episode in enumerate(episodes):
        if episode.max_steps == 0:
            yield i, episode_result(episode, [])
    live = [i for i, e in enumerate(episodes) if e.max_steps > 0]
    while live:
        running = [episodes[i] for i in live]
        observed = [e.observe() for e in running]
        decisions = decide(running, observed)
        follow(running, decisions)
        still = []
        for i, episode, (nominal, observation), decision in zip(
            live, running, observed, decisions, strict=True
        ):
            steps[i].append(episode.conclude(nominal, observation, decision))
            if steps[i][-1].outcome is None and len(steps[i]) < episode.max_steps:
                still.append(i)
            else:
                yield i, episode_result(episode, steps[i])
                steps[i], episodes[i] = [], None  # the result holds the arrays now
        live = still


def run_lockstep(
    specs: Sequence[EpisodeSpec],
    value_function: ValueFunction | None = None,
    grids: OracleGrids | None = None,
) -> list[EpisodeResult]:
    """Every result of ``lockstep_results``, in the order of ``specs``; each equals ``run_episode``'s."""
    results: list[EpisodeResult | None] = [None] * len(specs)
    for i, result in lockstep_results(specs, value_function, grids):
        results[i] = result
    return results
