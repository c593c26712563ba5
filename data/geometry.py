"""Plane geometry shared by training, calibration and the simulator's tests (docs/data.md).

Plain numpy functions over leading batch shapes: angle wrapping, frame changes into the frame of
an origin pose, the exact 2-D LiDAR renderer for circular obstacles, and the visibility test of
points against a scan. Positions in m, angles in rad, poses (px, py, theta). The rotation, the
change into an origin's frame and the angle wrap live in ``ocr_vn.utils`` (the robot side uses
them too) and are re-exported here.
"""

from __future__ import annotations

import numpy as np

from ocr_vn.spec import LidarSpec
from ocr_vn.utils import rotate, to_origin_frame, wrap_angle

__all__ = [
    "LidarSpec",
    "from_origin_frame",
    "gradient_to_origin_frame",
    "render_scan",
    "rotate",
    "scan_range_at",
    "segment_clear",
    "to_origin_frame",
    "visible",
    "wrap_angle",
]


def from_origin_frame(relative: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """The inverse of ``to_origin_frame``: origin-frame states (..., 3) back in the world frame."""
    position = origins[..., :2] + rotate(relative[..., :2], origins[..., 2])
    return np.concatenate([position, wrap_angle(relative[..., 2] + origins[..., 2])[..., None]], axis=-1)


def gradient_to_origin_frame(gradient: np.ndarray, origin_theta: np.ndarray) -> np.ndarray:
    """World gradient (..., 3) = (dV/dpx, dV/dpy, dV/dtheta) as dV/dx_r in the origin frame.

    dV/dp_r = R(-theta_o) dV/dp; dV/dtheta_r = dV/dtheta.
    """
    return np.concatenate([rotate(gradient[..., :2], -origin_theta), gradient[..., 2:]], axis=-1)


def render_scan(poses: np.ndarray, obstacles: np.ndarray, lidar: LidarSpec) -> np.ndarray:
    """Exact LiDAR scans of circular obstacles.

    Each ray's range is its first intersection with a circle (the quadratic's smaller root); a
    sensor inside a circle reads 0 before clipping. Readings are clipped to the spec's range.

    Args:
        poses: (..., 3) robot poses (m, m, rad); the sensor sits at the mounting offset.
        obstacles: (n, 3) circles (cx, cy, r) in m; n may be 0.
        lidar: the sensor.

    Returns:
        (..., num_rays) float64 ranges in m.
    """
    poses = np.asarray(poses, dtype=np.float64)
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    sensor = lidar.sensor_positions(poses)
    angles = poses[..., 2, None] + lidar.bearings()
    direction = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (..., R, 2)
    offset = sensor[..., None, :] - obstacles[:, :2]  # (..., n, 2) from each centre to the sensor
    b = np.einsum("...rk,...nk->...rn", direction, offset)  # (..., R, n) = u . (o - c)
    c = np.sum(offset**2, axis=-1) - obstacles[:, 2] ** 2  # (..., n), negative inside
    discriminant = b**2 - c[..., None, :]
    root = np.sqrt(np.maximum(discriminant, 0.0))
    near = -b - root
    hit = (discriminant >= 0) & (near >= 0)
    distance = np.where(hit, near, np.inf)
    distance = np.where(c[..., None, :] < 0, 0.0, distance)  # the sensor is inside this circle
    ranges = distance.min(axis=-1, initial=np.inf)
    ranges = np.where(np.isinf(ranges), lidar.max_range, ranges)
    return np.clip(ranges, lidar.min_range, lidar.max_range)


def scan_range_at(scan: np.ndarray, bearing: np.ndarray, num_rays: int) -> np.ndarray:
    """The scan's range at relative bearings, linearly interpolated between rays, periodic.

    Args:
        scan: (..., num_rays) ranges (m).
        bearing: (..., K) bearings relative to the heading (rad).

    Returns:
        (..., K) ranges in m.
    """
    position = (wrap_angle(bearing) + np.pi) * (num_rays / (2 * np.pi))
    lower = np.floor(position)
    weight = position - lower
    i0 = lower.astype(np.int64) % num_rays
    i1 = (i0 + 1) % num_rays
    r0 = np.take_along_axis(scan, i0, axis=-1)
    r1 = np.take_along_axis(scan, i1, axis=-1)
    return (1 - weight) * r0 + weight * r1


def segment_clear(start: np.ndarray, end: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Whether the segments start -> end (..., 2) miss every circle (n, 3)."""
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    d = end - start
    length2 = np.maximum(np.sum(d**2, axis=-1, keepdims=True), 1e-300)
    to_center = obstacles[:, :2] - start[..., None, :]  # (..., n, 2)
    t = np.clip(np.einsum("...k,...nk->...n", d, to_center) / length2, 0.0, 1.0)
    closest = start[..., None, :] + t[..., None] * d[..., None, :]
    gap = np.sum((closest - obstacles[:, :2]) ** 2, axis=-1) - obstacles[:, 2] ** 2
    return np.all(gap > 0, axis=-1)


def visible(
    poses: np.ndarray, scans: np.ndarray, points: np.ndarray, obstacles: np.ndarray, lidar: LidarSpec
) -> np.ndarray:
    """Which points the sensor sees: within the scan's range at their bearing, with a clear line.

    The scan test is what the scan shows (ranges interpolated between rays); the exact
    line-of-sight test against the obstacles also rules out the shadows of obstacles that fall
    between two rays.

    Args:
        poses: (B, 3) robot poses at which the scans were taken.
        scans: (B, num_rays) ranges (m).
        points: (B, K, 2) world positions (m).
        obstacles: (n, 3) circles.
        lidar: the sensor.

    Returns:
        (B, K) bool.
    """
    sensor = lidar.sensor_positions(poses)[:, None, :]
    offset = points - sensor
    distance = np.hypot(offset[..., 0], offset[..., 1])
    bearing = np.arctan2(offset[..., 1], offset[..., 0]) - poses[:, None, 2]
    in_scan = distance <= scan_range_at(scans, bearing, lidar.num_rays)
    return in_scan & segment_clear(np.broadcast_to(sensor, points.shape), points, obstacles)
