"""A nominal that turns in place beside a wall, with and without the speed limit: prints how often
and how fast the filter drove (docs/decisions/speed-limit.md).

The robot starts at the origin heading along a straight wall at ``--walls`` m to its left; the
nominal asks for v = 0, w = 1.57 rad/s for 100 control steps of 0.02 s. The scan (every fifth
step, as a 10 Hz LiDAR) is the exact range to the wall's line; the pose follows the unicycle with
the filtered twist. For each wall distance and setting it prints the steps with v > 0.1 m/s and
the largest v:

    python docs/scripts/speed_limit_wall.py [--onnx artifacts/export/ocr_vn.onnx]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ocr_vn.runtime import DisturbanceEstimator, SafetyFilter, SpeedLimit, ValueFunction
from ocr_vn.utils import wrap_angle

ROOT = Path(__file__).resolve().parents[2]
NOMINAL = np.array([0.0, 1.57])  # m/s, rad/s: turn in place
PERIOD = 0.02  # s
STEPS = 100
SCAN_EVERY = 5  # control steps per scan


def wall_scan(value_function: ValueFunction, pose: np.ndarray, wall: float) -> np.ndarray:
    """(num_rays,) ranges (m) from ``pose`` (x, y, theta) to the line y = ``wall``, clipped to the LiDAR's."""
    lidar = value_function.spec.lidar
    rise = np.sin(pose[2] + lidar.bearings())
    with np.errstate(divide="ignore"):
        distance = (wall - pose[1]) / rise
    hits = np.isfinite(distance) & (distance > 0)
    return np.clip(np.where(hits, distance, lidar.max_range), lidar.min_range, lidar.max_range)


def relative(pose: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(3,) ``pose`` in the frame of ``origin`` (both x, y, theta)."""
    c, s = math.cos(origin[2]), math.sin(origin[2])
    dx, dy = pose[:2] - origin[:2]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(pose[2] - origin[2])])


def forward_speeds(value_function: ValueFunction, wall: float, limit: SpeedLimit | None) -> np.ndarray:
    """(STEPS,) the filtered forward speed (m/s) at each step of one closed loop beside the wall."""
    spec = value_function.spec
    estimator = DisturbanceEstimator(PERIOD, spec.disturbance_lo, spec.disturbance_hi)
    safety = SafetyFilter(value_function, estimator=estimator, speed_limit=limit)
    pose, applied, speeds = np.zeros(3), None, []
    for step in range(STEPS):
        if step % SCAN_EVERY == 0:
            origin, scan = pose.copy(), wall_scan(value_function, pose, wall)
        twist, _ = safety(NOMINAL, relative(pose, origin), scan, pose=pose.copy(), applied_twist=applied)
        speeds.append(twist[0])
        pose = pose + PERIOD * np.array(
            [twist[0] * math.cos(pose[2]), twist[0] * math.sin(pose[2]), twist[1]]
        )
        applied = twist
    return np.array(speeds)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--onnx", type=Path, default=ROOT / "artifacts" / "export" / "ocr_vn.onnx")
    parser.add_argument("--walls", type=float, nargs="+", default=[0.9, 1.2], help="m, to the left")
    args = parser.parse_args(argv)
    value_function = ValueFunction.load(args.onnx, batch_invariant=True)
    for limit in (None, SpeedLimit()):
        label = (
            "whole box"
            if limit is None
            else f"speed limit {limit.share:g} x nominal, floor {limit.floor:g} m/s"
        )
        for wall in args.walls:
            speeds = forward_speeds(value_function, wall, limit)
            faster = int((speeds > 0.1).sum())
            print(
                f"wall at {wall:g} m, {label}: {faster} of {STEPS} steps with v > 0.1 m/s, largest v "
                f"{speeds.max():.2f} m/s"
            )


if __name__ == "__main__":
    main()
