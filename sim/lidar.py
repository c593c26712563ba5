"""The simulated LiDAR: ``mujoco.mj_multiRay`` from the sensor, against obstacles only (docs/benchmark.md).

The rays leave at ``scene.lidar_height``, so one sensor serves every scene that has one (the disc's
mid-height in ``sim.robots.disc``, the trunk's top plate in ``sim.robots.go1``). ``scan_points``
turns recorded scans back into world points, for the video and the log.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ocr_vn.spec import LidarSpec
from sim.arena import OBSTACLE_GROUP
from sim.types import Scene


class MujocoLidar:
    """Ray-casts ``spec.num_rays`` flat rays at bearings heading + linspace(-pi, pi, endpoint=False).

    Misses read ``max_range``; every reading is clipped to [min_range, max_range].
    """

    def __init__(self, scene: Scene, spec: LidarSpec):
        """``scene``: any scene with ``model``, ``data``, ``robot_body``, ``pose`` and ``lidar_height``."""
        self.scene = scene
        self.spec = spec
        self._groups = np.zeros(6, dtype=np.uint8)
        self._groups[OBSTACLE_GROUP] = 1
        self._ids = np.zeros(spec.num_rays, dtype=np.int32)
        self._dist = np.zeros(spec.num_rays, dtype=np.float64)
        self._directions = np.zeros((spec.num_rays, 3))  # flat rays: z stays 0
        self._flat_directions = self._directions.ravel()  # a view: what mj_multiRay reads
        self._origin = np.zeros(3)
        # a sensor at the body's origin sits at the pose itself (no rotation of a zero offset)
        self._centred = spec.mounting_offset == (0.0, 0.0)

    def scan(self, pose: np.ndarray | None = None) -> np.ndarray:
        """(num_rays,) ranges in m from ``pose`` (default: the robot's true pose)."""
        pose = self.scene.pose if pose is None else np.asarray(pose, dtype=np.float64)
        spec, origin, directions = self.spec, self._origin, self._directions
        origin[:2] = pose[:2] if self._centred else spec.sensor_positions(pose)
        origin[2] = self.scene.lidar_height
        angles = pose[2] + spec.bearings()
        directions[:, 0], directions[:, 1] = np.cos(angles), np.sin(angles)
        mujoco.mj_multiRay(
            self.scene.model, self.scene.data, origin, self._flat_directions, self._groups, True,
            self.scene.robot_body, self._ids, self._dist, None, spec.num_rays, spec.max_range,
        )  # fmt: skip
        ranges = np.where(self._ids >= 0, self._dist, spec.max_range)
        np.maximum(ranges, spec.min_range, out=ranges)
        return np.minimum(ranges, spec.max_range, out=ranges)


def scan_points(scans: np.ndarray, scan_poses: np.ndarray, lidar: LidarSpec) -> tuple[np.ndarray, np.ndarray]:
    """The world position of every reading and whether it hit something.

    Args:
        scans: (..., num_rays) ranges (m), misses reading ``lidar.max_range``.
        scan_poses: (..., 3) the pose (m, m, rad) each scan was taken at.
        lidar: the sensor (bearings, mounting offset, max range).

    Returns:
        (..., num_rays, 2) the end points (x, y) in m in the world frame, and (..., num_rays) bool,
        True where the ray hit an obstacle before ``max_range``.
    """
    scans, scan_poses = np.asarray(scans, dtype=np.float64), np.asarray(scan_poses, dtype=np.float64)
    if scans.shape[-1] != lidar.num_rays or scan_poses.shape[-1] != 3:
        raise ValueError(
            f"expected scans (..., {lidar.num_rays}) and scan poses (..., 3), got {scans.shape} and "
            f"{scan_poses.shape}"
        )
    sensor = lidar.sensor_positions(scan_poses)[..., None, :]
    angles = scan_poses[..., 2:3] + lidar.bearings()
    points = sensor + scans[..., None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    return points, scans < lidar.max_range
