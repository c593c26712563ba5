"""The runtime's ``SafetyFilter`` as a ``sim.types.Filter``: OCR on the network, the oracle on the truth."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ocr_vn.runtime import SafetyFilter
from sim.filters.oracle import ExactValue
from sim.types import Decision, Observation


class NoFilter:
    """Passes the nominal twist."""

    delta = None

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        return Decision(nominal, False)

    @classmethod
    def decide_many(
        cls, filters: Sequence[NoFilter], nominals: Sequence[np.ndarray], observations: Sequence[Observation]
    ) -> list[Decision]:
        return one_by_one(filters, nominals, observations)


class RuntimeFilter:
    """``ocr_vn.runtime.SafetyFilter`` called with an ``Observation`` (OCR and its ablations).

    Args:
        safety: the runtime filter (its value function, mode, estimator, delta and objective).
    """

    def __init__(self, safety: SafetyFilter):
        self.safety = safety
        self.delta = safety.delta

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        """``decide_many`` of one."""
        return self.decide_many([self], [nominal], [observation])[0]

    @classmethod
    def decide_many(
        cls,
        filters: Sequence[RuntimeFilter],
        nominals: Sequence[np.ndarray],
        observations: Sequence[Observation],
    ) -> list[Decision]:
        """The decisions of many episodes' filters at one step, one batched network query per model.

        Each filter's query and decision are ``SafetyFilter.query`` and ``decide``, the runtime
        filter's own; a simulator's network is batch-invariant (``ValueFunction``), so a decision
        does not depend on the batch it was made in.
        """
        queries = [
            f.safety.query(
                n, o.relative_state, o.scan, o.scan_age, o.pose, o.applied_twist
            )
            for f, n, o in zip(filters, nominals, observations, strict=True)
        ]  # fmt: skip
        answers: list[tuple[float, np.ndarray] | None] = [None] * len(filters)
        models: dict[int, list[int]] = {}
        for i, f in enumerate(filters):
            models.setdefault(id(f.safety.value_function), []).append(i)
        for members in models.values():
            value, grad = filters[members[0]].safety.value_function(
                np.array([queries[i].relative_state for i in members]),
                np.array([queries[i].bound for i in members]),
                np.array([queries[i].scan for i in members]),
            )
            for row, i in enumerate(members):
                answers[i] = (value[row], grad[row])
        decisions = []
        for f, query, (value, grad) in zip(filters, queries, answers, strict=True):
            twist, record = f.safety.decide(query, value, grad)
            decisions.append(Decision(twist, record.active, record))
        return decisions


class OracleFilter:
    """The runtime filter on the exact value: the one filter that reads the simulator's truth.

    With a lead (``SafetyFilter.lead``) the exact value is read at the true pose moved by the
    motion the lead predicts from the estimated poses, as OCR reads its network at the estimate
    moved so.

    Args:
        safety: a ``SafetyFilter`` whose value function is ``exact``.
        exact: the exact value of the true scene.
        true_pose: () -> (3,) the robot's true pose at this step's observation, given at
            construction (an ``Observation`` never carries it).
    """

    def __init__(self, safety: SafetyFilter, exact: ExactValue, true_pose: Callable[[], np.ndarray]):
        self.safety, self.exact, self.true_pose = safety, exact, true_pose
        self.delta = safety.delta

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        o, safety = observation, self.safety
        query = safety.query(nominal, o.relative_state, o.scan, o.scan_age, o.pose, o.applied_twist)
        true_pose = self.true_pose() if safety.lead is None else safety.lead.advance(self.true_pose())
        self.exact.locate(true_pose, query.relative_state)
        twist, record = safety.decide(query, *self.exact(query.relative_state, query.bound, query.scan))
        return Decision(twist, record.active, record)

    @classmethod
    def decide_many(
        cls,
        filters: Sequence[OracleFilter],
        nominals: Sequence[np.ndarray],
        observations: Sequence[Observation],
    ) -> list[Decision]:
        """Each episode's own call: the exact value is its scene's grid, no network to batch."""
        return one_by_one(filters, nominals, observations)


def one_by_one(
    filters: Sequence[NoFilter | OracleFilter],
    nominals: Sequence[np.ndarray],
    observations: Sequence[Observation],
) -> list[Decision]:
    """The batch of a filter whose kernel is one episode's call: each filter's own call in turn."""
    return [f(n, o) for f, n, o in zip(filters, nominals, observations, strict=True)]
