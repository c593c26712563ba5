"""Episodes in lockstep: many episodes advance together, one control step at a time.

``lockstep_results`` builds one ``sim.episode.Episode`` per spec and steps them all with the parts
of ``Episode.step``: each episode's ``observe`` (pose estimate, LiDAR, planner), then the
filters' decisions for all of them (``sim.episode.decide``: one ``decide_many`` per filter class,
so the OCR filters make one network query per model), then the low-level controllers
(``sim.episode.follow``: one ``step_many`` per controller class, the disc trackers' force law for
every robot in one compiled loop), then each ``conclude``; an episode that ends drops out. A lone
episode takes the same functions with a batch of one, and the simulator's network queries are
batch-invariant (``ValueFunction(batch_invariant=True)``), so each episode's outcome, duration and
trajectory equal ``run_episode``'s for the same spec (``tests/test_lockstep.py``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from ocr_vn.runtime import ValueFunction
from sim.episode import Episode, decide, episode_result, follow
from sim.filters.grids import OracleGrids
from sim.types import EpisodeResult, EpisodeSpec, Step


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
