"""The agile policy's and the reach-avoid network's inputs (numpy only).

One observation is a float32 vector of ``FEATURES`` entries:

- ``SECTORS`` LiDAR sectors: the nearest reading of each group of adjacent rays (the scan in the
  robot frame, from straight behind, counter-clockwise), clipped at ``NEAR_RANGE`` and divided by
  it, so 1 reads "nothing within 4 m";
- the goal in the robot frame: its distance clipped at ``GOAL_RANGE`` and divided by it, and the
  cosine and sine of its bearing;
- the robot's twist (v m/s, w rad/s), each divided by ``BOX``'s largest magnitude.

An action is a point of [-1, 1]^2, the affine image of ``BOX``: the contract's default twist box,
which the policy was trained on; a robot that tracks a smaller box clips the twist into it.

The twist is the pose estimate's finite difference over one control period (``TwistEstimate``),
as a robot without a velocity sensor would have it, the same in training and at deployment.
"""

from __future__ import annotations

import math

import numpy as np

from ocr_vn.spec import DeploymentSpec
from ocr_vn.utils import wrap_angle

SECTORS = 25
NEAR_RANGE = 4.0  # m
GOAL_RANGE = 10.0  # m
FEATURES = SECTORS + 5
BOX = DeploymentSpec().control  # v in [0, 2] m/s, w in [-2, 2] rad/s
_LO, _HI = BOX.lo, BOX.hi
_TWIST_SCALE = np.maximum(np.abs(_LO), np.abs(_HI))


class TwistEstimate:
    """The robot's twist (v m/s, w rad/s) from two consecutive pose estimates ``period`` s apart;
    zero before the second."""

    def __init__(self, period: float):
        self.period = period
        self._previous: np.ndarray | None = None
        self.twist = np.zeros(2)

    def update(self, pose: np.ndarray) -> np.ndarray:
        """Takes the pose estimate (3,) of this control step; returns the twist (2,)."""
        pose = np.asarray(pose, dtype=float)
        if self._previous is not None:
            dx, dy = pose[:2] - self._previous[:2]
            heading = self._previous[2]
            forward = dx * math.cos(heading) + dy * math.sin(heading)
            turn = float(wrap_angle(pose[2] - heading))
            self.twist = np.array([forward, turn]) / self.period
        self._previous = pose.copy()
        return self.twist


def observation(pose: np.ndarray, scan: np.ndarray, goal: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """(FEATURES,) float32 for pose (3,), scan (num_rays,) m, goal (2,) m and twist (2,).

    ``num_rays`` must be a multiple of ``SECTORS``.
    """
    scan = np.asarray(scan, dtype=float)
    if scan.shape[-1] % SECTORS:
        raise ValueError(f"a scan of {scan.shape[-1]} rays does not split into {SECTORS} sectors")
    sectors = np.minimum(scan.reshape(SECTORS, -1).min(axis=1), NEAR_RANGE) / NEAR_RANGE
    dx, dy = np.asarray(goal, dtype=float) - pose[:2]
    bearing = math.atan2(dy, dx) - pose[2]
    out = np.empty(FEATURES, dtype=np.float32)
    out[:SECTORS] = sectors
    out[SECTORS:] = (
        min(math.hypot(dx, dy), GOAL_RANGE) / GOAL_RANGE,
        math.cos(bearing),
        math.sin(bearing),
        *(np.asarray(twist, dtype=float) / _TWIST_SCALE),
    )
    return out


def twist_of_action(action: np.ndarray) -> np.ndarray:
    """The twist (..., 2) in ``BOX`` of a policy action (..., 2) in [-1, 1]^2 (clipped)."""
    unit = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    return _LO + (unit + 1.0) * 0.5 * (_HI - _LO)


def action_of_twist(twist: np.ndarray) -> np.ndarray:
    """The inverse of ``twist_of_action`` (..., 2)."""
    return 2.0 * (np.asarray(twist, dtype=float) - _LO) / (_HI - _LO) - 1.0
