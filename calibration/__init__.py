"""Calibration stage: conformal bound on the value network's over-estimation (paper Theorem 1)."""
