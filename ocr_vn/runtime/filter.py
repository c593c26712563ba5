"""The OCR safety filter (paper eq. 15; SPEC section 9): nominal twist when safe, the QP otherwise.

With V_psi queried at x_r (the pose relative to where the latest scan was taken), the filter
passes the nominal twist when V_psi > delta and otherwise returns the exact solution of the QP of
eq. 16 (``solve_filter_qp``). Modes: ``ocr`` (estimated disturbance bound, calibrated delta),
``ocr_no_de`` (bound fixed at zero), ``ocr_no_cal`` (delta = 0).

Sensor faults never stop the control loop. A NaN, infinite or negative reading is not a miss (a
ray that hits nothing already reads the maximum range): it is read as the minimum range, so the
filter intervenes rather than trusts it. A scan of the wrong length, or one older than
``max_scan_age``, is replaced by a scan of minimum ranges. Each fault is counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocr_vn.runtime.estimator import DisturbanceEstimator
from ocr_vn.runtime.qp import solve_filter_qp
from ocr_vn.runtime.value_function import ValueFunction

MODES = ("ocr", "ocr_no_de", "ocr_no_cal")


@dataclass(frozen=True)
class FilterRecord:
    """Why the filter did what it did at one step.

    Attributes:
        value: V_psi at x_r (m).
        delta: the level it was compared with (m).
        bound: (2,) the disturbance bound fed to the network and the QP.
        active: whether the QP replaced the nominal twist.
        slack: the QP's slack (0 when inactive).
        faulty_rays: readings treated as faults at this step (all of them for a bad or stale scan).
        bound_clipped: whether the estimator clipped the bound to the trained range.
    """

    value: float
    delta: float
    bound: np.ndarray
    active: bool
    slack: float
    faulty_rays: int
    bound_clipped: bool


@dataclass
class FaultCounts:
    """Sensor faults seen since the filter was made."""

    bad_readings: int = 0
    wrong_length_scans: int = 0
    stale_scans: int = 0
    steps: int = 0
    interventions: int = 0


class SafetyFilter:
    """Filters nominal twists with a calibrated ``ValueFunction``.

    Args:
        value_function: the exported network with its metadata.
        mode: one of ``MODES``.
        estimator: the disturbance-bound estimator (mode ``ocr``); None uses the trained maximum.
        slack_weight: lambda of eq. 16 (paper 1e3).
        front_cone: full width (rad) of the cone of rays that count; readings outside it read as
            the maximum range (None: all rays).
        max_scan_age: scans older than this (s) count as stale.
        delta: the level to compare V_psi with (m); None uses the calibrated one (a delta sweep
            overrides it; mode ``ocr_no_cal`` always uses 0).
    """

    def __init__(
        self,
        value_function: ValueFunction,
        mode: str = "ocr",
        estimator: DisturbanceEstimator | None = None,
        slack_weight: float = 1e3,
        front_cone: float | None = None,
        max_scan_age: float = 0.5,
        delta: float | None = None,
    ):
        if mode not in MODES:
            raise ValueError(f"filter mode {mode!r} not found; available modes: {MODES}")
        if mode != "ocr_no_cal" and delta is None and value_function.delta is None:
            raise ValueError(f"mode {mode!r} needs a calibrated model (delta); use mode 'ocr_no_cal'")
        self.value_function = value_function
        self.mode = mode
        self.estimator = estimator
        self.slack_weight = slack_weight
        self.max_scan_age = max_scan_age
        self.delta = 0.0 if mode == "ocr_no_cal" else float(value_function.delta if delta is None else delta)
        self.lidar = value_function.spec.lidar
        self._box_lo, self._box_hi = value_function.spec.control.lo, value_function.spec.control.hi
        self._bound_lo = np.asarray(value_function.spec.disturbance_lo)
        self._bound_hi = np.asarray(value_function.spec.disturbance_hi)
        self._masked = None if front_cone is None else np.abs(self.lidar.bearings()) > front_cone / 2
        self.faults = FaultCounts()

    def clean_scan(self, scan: np.ndarray, age: float = 0.0) -> tuple[np.ndarray, int]:
        """The scan as the network should read it (num_rays,), and how many readings were faults."""
        lidar = self.lidar
        scan = np.asarray(scan, dtype=np.float64)
        if scan.shape != (lidar.num_rays,):
            self.faults.wrong_length_scans += 1
            return np.full(lidar.num_rays, lidar.min_range), lidar.num_rays
        if age > self.max_scan_age:
            self.faults.stale_scans += 1
            return np.full(lidar.num_rays, lidar.min_range), lidar.num_rays
        bad = ~np.isfinite(scan) | (scan < 0)
        cleaned = np.clip(np.where(bad, lidar.min_range, scan), lidar.min_range, lidar.max_range)
        if self._masked is not None:
            cleaned[self._masked] = lidar.max_range
        count = int(bad.sum())
        self.faults.bad_readings += count
        return cleaned, count

    def disturbance_bound(
        self, pose: np.ndarray | None, applied_twist: np.ndarray | None
    ) -> tuple[np.ndarray, bool]:
        """The bound for this step: zero (ocr_no_de), the estimator's, or the trained maximum."""
        if self.mode == "ocr_no_de":
            return np.clip(np.zeros(2), self._bound_lo, self._bound_hi), False
        if self.estimator is None or pose is None:
            return self._bound_hi.copy(), False
        estimate = self.estimator.update(pose, applied_twist)
        return estimate.bound, estimate.clipped

    def __call__(
        self,
        nominal: np.ndarray,
        relative_state: np.ndarray,
        scan: np.ndarray,
        scan_age: float = 0.0,
        pose: np.ndarray | None = None,
        applied_twist: np.ndarray | None = None,
    ) -> tuple[np.ndarray, FilterRecord]:
        """One control step.

        Args:
            nominal: (2,) the nominal twist (v m/s, w rad/s).
            relative_state: (3,) x_r, the pose relative to where ``scan`` was taken.
            scan: (num_rays,) the latest scan (m); faults are handled as the module says.
            scan_age: seconds since the scan was taken.
            pose: (3,) the pose estimate in a fixed frame, for the disturbance estimator.
            applied_twist: (2,) the twist applied since the previous step (None at the first).

        Returns:
            The twist to apply (2,) and the record of the decision.
        """
        nominal = np.asarray(nominal, dtype=np.float64)
        relative_state = np.asarray(relative_state, dtype=np.float64)
        if nominal.shape != (2,) or relative_state.shape != (3,):
            raise ValueError(
                f"expected nominal (2,) and relative_state (3,), got {nominal.shape} and "
                f"{relative_state.shape}"
            )
        cleaned, faulty = self.clean_scan(scan, scan_age)
        bound, clipped = self.disturbance_bound(pose, applied_twist)
        value, grad = self.value_function(relative_state, bound, cleaned)
        value = float(value)
        self.faults.steps += 1
        if value > self.delta:
            return nominal, FilterRecord(value, self.delta, bound, False, 0.0, faulty, clipped)
        twist, slack = solve_filter_qp(
            nominal, grad, relative_state[2], bound, self._box_lo, self._box_hi, self.slack_weight
        )
        self.faults.interventions += 1
        return twist, FilterRecord(value, self.delta, bound, True, float(slack), faulty, clipped)
