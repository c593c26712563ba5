"""The filters an episode can run (paper section VI): none, the OCR modes, oracle and cbf.

Every filter maps a nominal twist and what the robot observes at one control step to the twist
it applies, and says whether it intervened.

- ``none``: passes the nominal twist.
- ``ocr``, ``ocr_no_de``, ``ocr_no_cal``: ``ocr_vn.runtime.SafetyFilter`` on the exported network.
- ``oracle``: the same least-restrictive QP on an exact value grid solved by the data pipeline
  for the scene's true obstacles at a fixed disturbance bound, queried at the true pose; the
  reference that needs no learning.
- ``cbf``: a LiDAR-distance control barrier function: with d the nearest reading and b its
  bearing, h = d - robot_radius - margin and dh/dt = -v cos(b), the QP keeps dh/dt >= -alpha h.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data.environments import Environment
from data.fields import in_bounds, interpolate, value_and_gradient
from data.settings import GridSpec, SolverSpec
from ocr_vn.runtime import DisturbanceEstimator, FilterRecord, SafetyFilter, ValueFunction
from ocr_vn.runtime.qp import solve_filter_qp, solve_halfspace_qp
from ocr_vn.spec import ControlBox

FILTERS = ("none", "ocr", "ocr_no_de", "ocr_no_cal", "oracle", "cbf")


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


class NoFilter:
    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        return nominal, False


class OCRFilter:
    """The OCR filter in one of its modes, with a disturbance estimator for mode ``ocr``."""

    def __init__(self, value_function: ValueFunction, mode: str, control_period: float):
        estimator = None
        if mode == "ocr":
            estimator = DisturbanceEstimator(
                control_period, value_function.spec.disturbance_lo, value_function.spec.disturbance_hi
            )
        self.filter = SafetyFilter(value_function, mode=mode, estimator=estimator)
        self.records: list[FilterRecord] = []

    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        twist, record = self.filter(
            nominal, observation.relative_state, observation.scan, observation.scan_age,
            observation.pose, observation.applied_twist,
        )  # fmt: skip
        self.records.append(record)
        return twist, record.active


class OracleFilter:
    """The least-restrictive QP on the exact value of the true scene (V > 0 passes the nominal)."""

    def __init__(
        self,
        obstacles: np.ndarray,
        robot_radius: float,
        disturbance_bound: np.ndarray,
        grid: GridSpec,
        controls: ControlBox,
        solver: SolverSpec,
        margin: float = 0.1,
    ):
        from data.solve import BRTSolver  # JAX only here, for the reference filter

        self.grid, self.margin = grid, margin
        self.bound = np.asarray(disturbance_bound, dtype=float)
        value = (
            BRTSolver(grid, controls, solver, robot_radius).solve(Environment(obstacles, self.bound)).value
        )
        self.field = value_and_gradient(value, grid)
        self.lo, self.hi = np.array([controls.v[0], controls.w[0]]), np.array([controls.v[1], controls.w[1]])

    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        pose = observation.true_pose
        if not in_bounds(self.grid, pose[None])[0]:
            return nominal, False
        value, *grad = interpolate(self.field, self.grid, pose[None])[0]
        if value > self.margin:
            return nominal, False
        twist, _ = solve_filter_qp(nominal, np.array(grad), pose[2], self.bound, self.lo, self.hi)
        return twist, True


class BarrierFilter:
    """A LiDAR-distance CBF on the nearest reading (the common alternative users would pick)."""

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

    def __call__(self, nominal: np.ndarray, observation: Observation) -> tuple[np.ndarray, bool]:
        scan = np.where(np.isfinite(observation.scan), observation.scan, 0.0)
        nearest = int(np.argmin(scan))
        h = scan[nearest] - self.robot_radius - self.margin
        a = np.array([-np.cos(self.bearings[nearest]), 0.0])
        if a @ nominal >= -self.alpha * h:
            return nominal, False
        twist, _ = solve_halfspace_qp(nominal, a, -self.alpha * h, self.lo, self.hi)
        return twist, True
