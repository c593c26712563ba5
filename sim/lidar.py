"""The simulated LiDAR: ``mujoco.mj_multiRay`` from the sensor, against obstacles only (SPEC section 10).

The rays leave at ``scene.lidar_height``, so one sensor serves every scene that has one (the disc's
mid-height in ``sim.scene``, the trunk's top plate in ``sim.go1``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from data.geometry import LidarSpec
from sim.scene import OBSTACLE_GROUP, Scene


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

    def scan(self, pose: np.ndarray | None = None) -> np.ndarray:
        """(num_rays,) ranges in m from ``pose`` (default: the robot's true pose)."""
        pose = self.scene.pose if pose is None else np.asarray(pose, dtype=np.float64)
        sensor = self.spec.sensor_positions(pose)
        angles = pose[2] + self.spec.bearings()
        directions = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=-1)
        origin = np.array([sensor[0], sensor[1], self.scene.lidar_height])
        mujoco.mj_multiRay(
            self.scene.model, self.scene.data, origin, directions.ravel(), self._groups, True,
            self.scene.robot_body, self._ids, self._dist, None, self.spec.num_rays, self.spec.max_range,
        )  # fmt: skip
        ranges = np.where(self._ids >= 0, self._dist, self.spec.max_range)
        return np.clip(ranges, self.spec.min_range, self.spec.max_range)
