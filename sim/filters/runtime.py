"""The runtime's ``SafetyFilter`` as a ``sim.types.Filter``: OCR on the network, the oracle on the truth."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ocr_vn.runtime import SafetyFilter
from sim.filters.oracle import ExactValue
from sim.types import Decision, Observation


class NoFilter:
    """Passes the nominal twist."""

    delta = None

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        return Decision(nominal, False)


class RuntimeFilter:
    """``ocr_vn.runtime.SafetyFilter`` called with an ``Observation`` (OCR and its ablations).

    Args:
        safety: the runtime filter (its value function, mode, estimator, delta and objective).
    """

    def __init__(self, safety: SafetyFilter):
        self.safety = safety
        self.delta = safety.delta

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        twist, record = self.safety(
            nominal, observation.relative_state, observation.scan, observation.scan_age,
            observation.pose, observation.applied_twist,
        )  # fmt: skip
        return Decision(twist, record.active, record)


class OracleFilter(RuntimeFilter):
    """The runtime filter on the exact value: the one filter that reads the simulator's truth.

    Args:
        safety: a ``SafetyFilter`` whose value function is ``exact``.
        exact: the exact value of the true scene.
        true_pose: () -> (3,) the robot's true pose now, given at construction (an ``Observation``
            never carries it).
    """

    def __init__(self, safety: SafetyFilter, exact: ExactValue, true_pose: Callable[[], np.ndarray]):
        super().__init__(safety)
        self.exact, self.true_pose = exact, true_pose

    def __call__(self, nominal: np.ndarray, observation: Observation) -> Decision:
        self.exact.locate(self.true_pose(), observation.relative_state)
        return super().__call__(nominal, observation)
