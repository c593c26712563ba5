"""The filters an episode can run (paper section VI), as a registry of name -> factory.

Every filter maps a nominal twist and what the robot observes at one control step to the twist
it applies, and says whether it intervened; it keeps a ``FilterRecord`` per step where it has one
(``records``) and the level it compares the value with (``delta``, None where it has none).

- ``none``: passes the nominal twist.
- ``ocr``, ``ocr_no_de``, ``ocr_no_cal``: ``ocr_vn.runtime.SafetyFilter`` on the exported network.
- ``oracle``: the same ``SafetyFilter`` (estimator, objective, QP) on the exact value of the
  scene's true obstacles queried at the true pose instead of the network (``sim.oracle``), with
  V > 0.1 m passing the nominal and the estimator's bound rounded up to a 3 x 3 lattice over the
  trained range (each lattice point's grid solved once per scene): oracle versus ocr is the
  learning error alone.
- ``oracle_fixed``: the oracle at one fixed bound (``EpisodeSpec.oracle_bound``): oracle_fixed
  versus oracle is the estimator's value.
- ``cbf``: a LiDAR-distance control barrier function: with d the nearest reading and b its
  bearing, h = d - robot_radius - margin and dh/dt = -v cos(b), the QP keeps dh/dt >= -alpha h.

Adding a filter is one ``FILTERS`` entry: a factory of a ``FilterContext``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from ocr_vn.runtime import DisturbanceEstimator, FilterRecord, SafetyFilter, ValueFunction
from ocr_vn.runtime.qp import solve_halfspace_qp
from ocr_vn.spec import DeploymentSpec
from sim.oracle import ExactValue, FixedBound, LatticeEstimator, OracleGrids

if TYPE_CHECKING:
    from sim.episode import EpisodeSpec


@dataclass(frozen=True)
class Observation:
    """What a filter may use at one control step.

    Attributes:
        relative_state: (3,) the pose estimate relative to where the scan was taken.
        scan: (num_rays,) the latest scan (m).
        scan_age: s since the scan.
        pose: (3,) the pose estimate in the world frame.
        true_pose: (3,) the true pose (only the oracle reads it).
        applied_twist: (2,) the twist applied since the previous step (None at the first).
    """

    relative_state: np.ndarray
    scan: np.ndarray
    scan_age: float
    pose: np.ndarray
    true_pose: np.ndarray
    applied_twist: np.ndarray | None


@dataclass(frozen=True)
class FilterContext:
    """What a filter factory may read.

    Attributes:
        spec: the episode (obstacles, robot radius, control period, objective, delta, oracle bound).
        deployment: the contract (the model's, or the defaults without one): LiDAR, ranges, and the
            box the low-level policy tracks (inside the model's).
        value_function: the exported network, None without one.
        grids: the oracle's exact grids, shared by the episodes of one scene.
    """

    spec: EpisodeSpec
    deployment: DeploymentSpec
    value_function: ValueFunction | None
    grids: OracleGrids


class NoFilter:
    """Passes the nominal twist."""

    delta = None

    def __init__(self) -> None:
        self.records: list[FilterRecord] = []

    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        return nominal, False


class RuntimeFilter:
    """``ocr_vn.runtime.SafetyFilter`` called with an ``Observation``: OCR, or the oracle on the exact value.

    Args:
        safety: the runtime filter (its value function, mode, estimator, delta and objective).
        exact: the oracle's exact value function (told the true pose before each call); None for OCR.
    """

    def __init__(self, safety: SafetyFilter, exact: ExactValue | None = None):
        self.filter, self.exact = safety, exact
        self.delta = safety.delta
        self.records: list[FilterRecord] = []

    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        if self.exact is not None:
            self.exact.locate(observation.true_pose, observation.relative_state)
        twist, record = self.filter(
            nominal, observation.relative_state, observation.scan, observation.scan_age,
            observation.pose, observation.applied_twist,
        )  # fmt: skip
        self.records.append(record)
        return twist, record.active


class BarrierFilter:
    """A LiDAR-distance CBF on the nearest reading (the common alternative users would pick)."""

    delta = None

    def __init__(
        self,
        lidar_bearings: np.ndarray,
        robot_radius: float,
        lo: np.ndarray,
        hi: np.ndarray,
        alpha: float = 1.0,
        margin: float = 0.1,
    ):
        self.bearings, self.robot_radius = lidar_bearings, robot_radius
        self.lo, self.hi, self.alpha, self.margin = lo, hi, alpha, margin
        self.records: list[FilterRecord] = []

    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        scan = np.where(np.isfinite(observation.scan), observation.scan, 0.0)
        nearest = int(np.argmin(scan))
        h = scan[nearest] - self.robot_radius - self.margin
        a = np.array([-np.cos(self.bearings[nearest]), 0.0])
        if a @ nominal >= -self.alpha * h:
            return nominal, False
        twist, _ = solve_halfspace_qp(nominal, a, -self.alpha * h, self.lo, self.hi)
        return twist, True


@dataclass(frozen=True)
class FilterKind:
    """A registered filter.

    Attributes:
        build: ``FilterContext`` -> the filter.
        needs_model: whether it reads the exported network.
        takes_delta: whether ``EpisodeSpec.delta`` (a delta sweep) changes its level.
    """

    build: Callable[[FilterContext], Any]
    needs_model: bool = False
    takes_delta: bool = False


def _no_filter(context: FilterContext) -> NoFilter:
    return NoFilter()


def _ocr(context: FilterContext, mode: str) -> RuntimeFilter:
    if context.value_function is None:
        raise ValueError(f"filter {mode!r} needs the exported model (ValueFunction)")
    spec, ranges = context.spec, context.value_function.spec
    estimator = None
    if mode == "ocr":
        estimator = DisturbanceEstimator(spec.control_period, ranges.disturbance_lo, ranges.disturbance_hi)
    safety = SafetyFilter(
        context.value_function, mode=mode, estimator=estimator, delta=spec.delta, objective=spec.objective,
        box=context.deployment.control,
    )  # fmt: skip
    return RuntimeFilter(safety)


def _oracle_filter(context: FilterContext, estimator: LatticeEstimator | FixedBound) -> RuntimeFilter:
    exact = ExactValue(context.spec.obstacles, context.deployment, context.grids)
    safety = SafetyFilter(
        exact, mode="ocr", estimator=estimator, delta=exact.delta, objective=context.spec.objective
    )
    return RuntimeFilter(safety, exact)


def _oracle(context: FilterContext) -> RuntimeFilter:
    ranges = context.deployment
    estimator = DisturbanceEstimator(
        context.spec.control_period, ranges.disturbance_lo, ranges.disturbance_hi
    )
    return _oracle_filter(context, LatticeEstimator(estimator))


def _oracle_fixed(context: FilterContext) -> RuntimeFilter:
    return _oracle_filter(context, FixedBound(np.asarray(context.spec.oracle_bound)))


def _cbf(context: FilterContext) -> BarrierFilter:
    box = context.deployment.control
    return BarrierFilter(context.deployment.lidar.bearings(), context.spec.robot_radius, box.lo, box.hi)


FILTERS: dict[str, FilterKind] = {
    "none": FilterKind(_no_filter),
    "ocr": FilterKind(partial(_ocr, mode="ocr"), needs_model=True, takes_delta=True),
    "ocr_no_de": FilterKind(partial(_ocr, mode="ocr_no_de"), needs_model=True, takes_delta=True),
    "ocr_no_cal": FilterKind(partial(_ocr, mode="ocr_no_cal"), needs_model=True),
    "oracle": FilterKind(_oracle),
    "oracle_fixed": FilterKind(_oracle_fixed),
    "cbf": FilterKind(_cbf),
}


def filter_kind(name: str) -> FilterKind:
    """The filter registered as ``name``; a ValueError lists the available ones."""
    if name not in FILTERS:
        raise ValueError(f"filter {name!r} not found; available: {sorted(FILTERS)}")
    return FILTERS[name]
