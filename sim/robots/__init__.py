"""The robots an episode can run: name -> the scene it needs, the low-level policy that drives it
and the twists that policy really tracks.

A policy brings its own scene builder, so a robot with another body (the legged Go1 of
``sim.robots.go1``) plugs in beside the disc trackers of ``sim.robots.disc`` as one more entry.
Scenes are ``sim.types.Scene``s and controllers ``sim.types.LowLevelPolicy``s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from ocr_vn.runtime.profiles import robot_profile
from ocr_vn.spec import ControlBox
from sim.arena import SceneSpec
from sim.robots import disc
from sim.robots.go1 import model as go1
from sim.robots.go1.state import SensorSpec
from sim.robots.go1.trot import SLOW_TROT, TROT, GaitSpec, Go1Controller
from sim.types import EpisodeSpec, LowLevelPolicy, Scene


@dataclass(frozen=True)
class PolicyKind:
    """One registered low-level policy and its robot.

    Attributes:
        build_scene: ``SceneSpec`` -> the compiled scene the policy drives.
        make_controller: (scene, control_period s) -> the controller, ``step(twist)`` once per
            control period.
        box: the twists the policy really tracks, which the planner and the filter's QP are given
            (it must lie inside the model's box); None: the model's whole box.
        obstacle_height: m, the height of this robot's arena's obstacles.
        lidar_height: m, its LiDAR's scan plane at rest.
        articulated: whether the robot has links that its planar pose does not place (the Go1's
            legs, its trunk's height and attitude): its episodes then record the scene's
            generalized coordinates (``EpisodeResult.qpos``) for the video and the log.
        lead: s, how far ahead of the observed pose the filter queries the value
            (``ocr_vn.runtime.MotionLead``): about how late the policy follows a new command.
    """

    build_scene: Callable[[SceneSpec], Scene]
    make_controller: Callable[[Scene, float], LowLevelPolicy]
    box: ControlBox | None
    obstacle_height: float
    lidar_height: float
    articulated: bool = False
    lead: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lead) and self.lead >= 0):
            raise ValueError(f"a policy's lead must be a time >= 0 in s, got {self.lead}")

    def arena(self, spec: EpisodeSpec) -> SceneSpec:
        """The scene of episode ``spec`` for this robot (its obstacles' and LiDAR's heights)."""
        return SceneSpec(
            obstacles=np.asarray(spec.obstacles, dtype=float), robot_radius=spec.robot_radius,
            payload=spec.payload, friction=spec.friction, start=spec.start, timestep=spec.sim_dt,
            walls=spec.walls, obstacle_height=self.obstacle_height, lidar_height=self.lidar_height,
            movers=spec.movers, boxes=spec.boxes, patches=spec.patches, bumps=spec.bumps,
            bumps_seed=spec.bumps_seed,
        )  # fmt: skip


def _disc_tracker(name: str) -> PolicyKind:
    def controller(scene: disc.DiscScene, control_period: float) -> disc.Tracker:
        return disc.Tracker(scene, name, control_period)

    profile = robot_profile(name)  # the box and lead the robot node reads too
    return PolicyKind(
        disc.DiscScene.build, controller, profile.box, disc.DISC_HEIGHT, disc.LIDAR_HEIGHT,
        lead=profile.lead,
    )  # fmt: skip


def _go1_trot(gait: GaitSpec, sensors: SensorSpec | None, profile: str) -> PolicyKind:
    """The Go1 driven by the trot of ``gait``, planned and filtered with the box and lead of the robot
    profile ``profile`` (the box that gait tracks, ``sim.robots.go1.trot.tracked_box``), on the
    state its IMU and legs estimate with ``sensors`` (None: the simulator's true state)."""
    controller = partial(Go1Controller, gait=gait, sensors=sensors)
    kind = robot_profile(profile)
    return PolicyKind(
        go1.Go1Scene.build,
        controller,
        kind.box,
        go1.OBSTACLE_HEIGHT,
        go1.LIDAR_HEIGHT,
        articulated=True,
        lead=kind.lead,
    )


POLICIES: dict[str, PolicyKind] = {
    **{name: _disc_tracker(name) for name in disc.TRACKERS},
    # the legged robot: its MuJoCo Playground model needs `pip install --no-deps playground==0.2.0`;
    # two trots of one controller with different tracking characters (sim.robots.go1.trot), each on
    # the state its IMU and legs estimate (sim.robots.go1.state); go1_true_state reads the simulator's
    "go1": _go1_trot(TROT, SensorSpec(), "go1"),
    "go1_slow": _go1_trot(SLOW_TROT, SensorSpec(), "go1_slow"),
    "go1_true_state": _go1_trot(TROT, None, "go1"),
}


def policy_kind(name: str) -> PolicyKind:
    """The policy registered as ``name``; a ValueError lists the available ones."""
    if name not in POLICIES:
        raise ValueError(f"policy {name!r} not found; available: {sorted(POLICIES)}")
    return POLICIES[name]
