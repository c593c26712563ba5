"""Robot-side runtime (numpy and onnxruntime only): value-network wrapper, estimator, QP, filter."""

from ocr_vn.runtime.estimator import BoundEstimate, DisturbanceEstimator
from ocr_vn.runtime.filter import (
    MODES,
    OBJECTIVES,
    FilterRecord,
    Objective,
    SafetyFilter,
    SpeedLimit,
    StallDetector,
    TieBreak,
)
from ocr_vn.runtime.lead import MotionLead, motion_lead
from ocr_vn.runtime.qp import solve_filter_qp, tie_break_nominal
from ocr_vn.runtime.scan_adapter import OUTSIDE, ScanAdapter, ScanLayout
from ocr_vn.runtime.value_function import MetadataError, ValueFunction

__all__ = [
    "MODES",
    "OBJECTIVES",
    "OUTSIDE",
    "BoundEstimate",
    "DisturbanceEstimator",
    "FilterRecord",
    "MetadataError",
    "MotionLead",
    "Objective",
    "SafetyFilter",
    "ScanAdapter",
    "ScanLayout",
    "SpeedLimit",
    "StallDetector",
    "TieBreak",
    "ValueFunction",
    "motion_lead",
    "solve_filter_qp",
    "tie_break_nominal",
]
