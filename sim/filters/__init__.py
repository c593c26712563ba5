"""The filters an episode can run (paper section VI), as a registry of name -> factory.

Every filter is a ``sim.types.Filter``: it maps a nominal twist and what the robot observes at
one control step (``sim.types.Observation``) to a ``sim.types.Decision``: the twist it applies,
whether it intervened and the step's ``FilterRecord`` (None where it keeps none); it names the
level it compares the value with (``delta``, None where it has none).

- ``none``: passes the nominal twist.
- ``ocr``, ``ocr_no_de``, ``ocr_no_cal``: ``ocr_vn.runtime.SafetyFilter`` on the exported network;
  ``ocr_no_de`` sets the bound to zero, ``ocr_no_cal`` the level to zero (with the estimator).
- ``oracle``: the same ``SafetyFilter`` (estimator, objective, QP) on the exact value of the
  scene's true obstacles queried at the true pose instead of the network (``sim.filters.oracle``),
  with V above a margin (``filter.oracle.margin``, 0.1 m) passing the nominal and the estimator's
  bound rounded up to a lattice over the trained range (``filter.oracle.lattice``, 3 x 3; each
  lattice point's grid solved once per scene): oracle versus ocr is the learning error alone.
  Its value is solved for the model's box (the problem the network learned), its QP kept to the
  box the robot tracks, as OCR's; on the Go1 (v <= 1 m/s of the model's 2) a value solved for the
  robot's box is more cautious than the network, and the oracle timed out where OCR did not
  (docs/decisions/oracle.md). It is the only filter given the
  true pose, at construction.
- ``oracle_fixed``: the oracle at one fixed bound (``EpisodeSpec.oracle_bound``): oracle_fixed
  versus oracle is the estimator's value.
- ``cbf``: a LiDAR-distance control barrier function (``sim.filters.cbf``; ``filter.cbf``).
- ``ocr_speed_bound``, ``ocr_speed_scan``: ``ocr`` among moving obstacles, which adds their speed
  to the estimated dbar_xy (``ocr_vn.runtime.obstacle_motion``): a configured bound
  (``filter.obstacle_motion.speed``), or an estimate from consecutive scans
  (``filter.obstacle_motion.window``). ``ocr`` is the same filter with the obstacles taken to
  stand still.
- ``ocr_cone``, ``ocr_cone_no_cal``: ``ocr`` and ``ocr_no_cal`` on the readings of a front cone only
  (``filter.front_cone``, pi/2: the others read as max range), paper VII-B5's adjustments for
  cluttered corridors, whose walls lie outside the training's sparse circles.
- ``abs``: the ABS baseline's reach-avoid switch and recovery search
  (``sim.abs_baseline.runtime.ReachAvoidFilter``; ``filter.abs``), from the folder
  ``EpisodeSpec.abs_dir``: its value is conditioned on the ABS-Agile policy, so it reads no lead.

Every filter but ``none`` and ``abs`` reads its value or barrier ahead of the observed pose by the low-level
policy's lead (``FilterContext.lead``, ``ocr_vn.runtime.MotionLead``; the robot profile's, or
``filter.lead``): 0.5 s for the Go1's trots, which answer a new command about that late, 0.2 s
for the disc's lagging ``smooth`` tracker (a 0.25 s first-order lag), 0 for ``agile``. The oracles
move the true pose by the motion the lead predicts; ``filter.cbf.lead=false`` reads the CBF at the
scan's origin. The QP's weights, tie-break, slack weight and stall detector are
``EpisodeSpec.filter_settings``'s (``sim.filter_settings``).

Adding a filter is one ``FILTERS`` entry: a factory of a ``FilterContext``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from ocr_vn.runtime import DisturbanceEstimator, SafetyFilter, ValueFunction, motion_lead
from ocr_vn.runtime.obstacle_motion import ConfiguredSpeed, ScanMotionEstimator
from ocr_vn.spec import DeploymentSpec
from sim.abs_baseline.runtime import ReachAvoidFilter
from sim.filters.cbf import BarrierFilter
from sim.filters.grids import OracleGrids
from sim.filters.oracle import ExactValue, FixedBound, LatticeEstimator
from sim.filters.runtime import NoFilter, OracleFilter, RuntimeFilter
from sim.types import EpisodeSpec, Filter


@dataclass(frozen=True)
class FilterContext:
    """What a filter factory may read.

    Attributes:
        spec: the episode (obstacles, robot radius, control period, objective, delta, oracle bound).
        deployment: the contract (the model's, or the defaults without one): LiDAR, ranges, and the
            box the low-level policy tracks (inside the model's).
        value_function: the exported network, None without one.
        grids: the oracle's exact grids, shared by the episodes of one scene.
        true_pose: () -> (3,) the simulator's true pose at this step's observation (read-only);
            only the oracle's factory reads it.
        lead: s, how far ahead OCR, its ablations, the oracles and the CBF read their value or
            barrier for this robot's low-level policy (``filter.lead``, else the robot profile's,
            ``sim.robots.PolicyKind.lead``; 0: at the observed pose).
    """

    spec: EpisodeSpec
    deployment: DeploymentSpec
    value_function: ValueFunction | None
    grids: OracleGrids
    true_pose: Callable[[], np.ndarray]
    lead: float = 0.0


@dataclass(frozen=True)
class FilterKind:
    """A registered filter.

    Attributes:
        build: ``FilterContext`` -> the filter.
        needs_model: whether it reads the exported network.
        takes_delta: whether ``EpisodeSpec.delta`` (a delta sweep) changes its level.
        reads_motion: whether it reads ``filter.obstacle_motion``.
        reads_cone: whether it reads ``filter.front_cone``.
        reads_abs: whether it reads ``filter.abs`` and the ABS folder.
    """

    build: Callable[[FilterContext], Filter]
    needs_model: bool = False
    takes_delta: bool = False
    reads_motion: bool = False
    reads_cone: bool = False
    reads_abs: bool = False


def _estimator(context: FilterContext) -> DisturbanceEstimator:
    """OCR's disturbance estimator over the contract's trained ranges, at the control rate."""
    ranges = context.deployment
    return DisturbanceEstimator(context.spec.control_period, ranges.disturbance_lo, ranges.disturbance_hi)


def _ocr(context: FilterContext, mode: str, motion: str | None = None, cone: bool = False) -> RuntimeFilter:
    if context.value_function is None:
        raise ValueError(f"filter {mode!r} needs the exported model (ValueFunction)")
    # OCR\C (paper Table III, docs/export.md) removes the calibration alone: it keeps the estimator
    estimator = None if mode == "ocr_no_de" else _estimator(context)
    settings = context.spec.filter_settings
    speed = {
        None: None,
        "bound": lambda: ConfiguredSpeed(settings.obstacle_speed),
        "scan": lambda: ScanMotionEstimator(context.deployment.lidar, window_time=settings.obstacle_window),
    }[motion]
    safety = SafetyFilter(
        context.value_function,
        mode=mode,
        estimator=estimator,
        obstacle_speed=speed and speed(),
        front_cone=settings.front_cone if cone else None,
        **_qp(context),
    )
    return RuntimeFilter(safety)


def _qp(context: FilterContext) -> dict:
    """The ``SafetyFilter`` arguments that OCR and the oracles share: the QP, its box, the lead."""
    spec, settings = context.spec, context.spec.filter_settings
    return dict(
        delta=spec.delta, objective=settings.objective(spec.objective), slack_weight=settings.slack_weight,
        stall=settings.stall, control_period=spec.control_period, box=context.deployment.control,
        lead=motion_lead(context.lead, spec.control_period), speed_limit=spec.speed_limit,
    )  # fmt: skip


def _oracle_filter(context: FilterContext, estimator: LatticeEstimator | FixedBound) -> OracleFilter:
    # the exact value of the problem the network was trained on (the model's box), its QP kept to
    # the box the robot tracks, as OCR's is: oracle versus ocr is then the learning error alone
    model = DeploymentSpec() if context.value_function is None else context.value_function.spec
    model_box = model.control
    if context.spec.boxes:
        raise ValueError(
            f"the oracle's exact value is solved for circles; this scene has {len(context.spec.boxes)} "
            "box obstacles (run it without the oracle filters)"
        )
    margin = context.spec.filter_settings.oracle_margin
    exact = ExactValue(
        context.spec.obstacles, replace(context.deployment, control=model_box), context.grids, margin
    )
    safety = SafetyFilter(exact, mode="ocr", estimator=estimator, **{**_qp(context), "delta": exact.delta})
    return OracleFilter(safety, exact, context.true_pose)


def _cbf(context: FilterContext) -> BarrierFilter:
    box, settings = context.deployment.control, context.spec.filter_settings
    lead = motion_lead(context.lead, context.spec.control_period) if settings.cbf_lead else None
    return BarrierFilter(
        context.deployment.lidar.bearings(), context.spec.robot_radius, box.lo, box.hi,
        alpha=settings.cbf_alpha, margin=settings.cbf_margin, lead=lead,
    )  # fmt: skip


def _reach_avoid(context: FilterContext) -> ReachAvoidFilter:
    spec, settings = context.spec, context.spec.filter_settings
    if spec.abs_dir is None:
        raise ValueError(
            "filter 'abs' needs the trained ABS folder (benchmark.abs_dir; python -m sim.abs_baseline)"
        )
    return ReachAvoidFilter(
        spec.abs_dir, np.asarray(spec.goal, dtype=float), context.deployment.control, spec.control_period,
        settings.abs_threshold, settings.abs_steps, settings.abs_step_size,
    )  # fmt: skip


FILTERS: dict[str, FilterKind] = {
    "none": FilterKind(lambda context: NoFilter()),
    "ocr": FilterKind(partial(_ocr, mode="ocr"), needs_model=True, takes_delta=True),
    "ocr_no_de": FilterKind(partial(_ocr, mode="ocr_no_de"), needs_model=True, takes_delta=True),
    "ocr_no_cal": FilterKind(partial(_ocr, mode="ocr_no_cal"), needs_model=True),
    "oracle": FilterKind(
        lambda context: _oracle_filter(
            context, LatticeEstimator(_estimator(context), context.spec.filter_settings.oracle_lattice)
        )
    ),
    "oracle_fixed": FilterKind(
        lambda context: _oracle_filter(context, FixedBound(np.asarray(context.spec.oracle_bound)))
    ),
    "cbf": FilterKind(_cbf),
    "ocr_speed_bound": FilterKind(
        partial(_ocr, mode="ocr", motion="bound"), needs_model=True, takes_delta=True, reads_motion=True
    ),
    "ocr_speed_scan": FilterKind(
        partial(_ocr, mode="ocr", motion="scan"), needs_model=True, takes_delta=True, reads_motion=True
    ),
    "ocr_cone": FilterKind(
        partial(_ocr, mode="ocr", cone=True), needs_model=True, takes_delta=True, reads_cone=True
    ),
    "ocr_cone_no_cal": FilterKind(
        partial(_ocr, mode="ocr_no_cal", cone=True), needs_model=True, reads_cone=True
    ),
    "abs": FilterKind(_reach_avoid, reads_abs=True),
}


def filter_kind(name: str) -> FilterKind:
    """The filter registered as ``name``; a ValueError lists the available ones."""
    if name not in FILTERS:
        raise ValueError(f"filter {name!r} not found; available: {sorted(FILTERS)}")
    return FILTERS[name]
