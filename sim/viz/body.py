"""The robot's body in a replay (the video's and the log's): its scene, where it was at a step, and
the height its LiDAR scanned from.

A disc is placed by its planar pose alone (its qpos is x, y, yaw); an articulated robot
(``sim.robots.PolicyKind.articulated``: the Go1) by the generalized coordinates its episode
recorded, ``EpisodeResult.qpos``: the trunk's position and attitude and every joint angle, so the
replay shows its legs, its trunk's height and its sway as they were.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim.episode import scan_steps
from sim.movers import SceneMovers
from sim.robots import policy_kind
from sim.types import EpisodeResult, EpisodeSpec, Scene


def replay_scene(spec: EpisodeSpec) -> Scene:
    """The compiled scene of ``spec``'s robot in its own arena (``PolicyKind.build_scene``)."""
    kind = policy_kind(spec.policy)
    return kind.build_scene(kind.arena(spec))


def check_replayable(spec: EpisodeSpec, result: EpisodeResult, scene: Scene) -> None:
    """A ValueError unless ``result`` places ``scene``'s robot at every step: an articulated
    robot needs ``result.qpos`` of (T, nq)."""
    if not policy_kind(spec.policy).articulated:
        return
    expected = (len(result.poses), scene.model.nq)
    got = None if result.qpos is None else tuple(np.shape(result.qpos))
    if got != expected:
        raise ValueError(
            f"policy {spec.policy!r} is replayed from its joints: result.qpos must be {expected} "
            f"(the episode's recorded qpos), got {got}"
        )


def place(scene: Scene, result: EpisodeResult, step: int) -> None:
    """Puts the robot of ``scene`` where it was at the start of control step ``step`` (and its
    movers where they were during it) and updates
    the bodies' frames (``mj_kinematics``: ``xpos``, ``xquat``, ``geom_xpos``, ...)."""
    if result.qpos is None:
        scene.data.qpos[:3] = result.poses[step]
    else:
        scene.data.qpos[:] = result.qpos[step]
    if result.movers is not None:
        SceneMovers.show(scene.model, scene.data, scene.spec.movers, result.movers[step])
    mujoco.mj_kinematics(scene.model, scene.data)


def scan_heights(spec: EpisodeSpec, result: EpisodeResult, scene: Scene) -> np.ndarray:
    """(T,) m, the height of the LiDAR's ray origins when each step's latest scan was taken
    (``scene.lidar_height`` with the robot placed at that scan's step): the disc's constant, the
    Go1's trunk height plus its mounting height, bobbing with the gait."""
    taken = scan_steps(spec, len(result.poses))
    heights = {}
    for k in np.unique(taken).tolist():
        place(scene, result, k)
        heights[k] = scene.lidar_height
    return np.array([heights[k] for k in taken.tolist()], dtype=float)
