"""The low-level policies an episode can run: name -> the scene it needs and the controller it is.

A policy brings its own scene builder, so that a robot with another body (the legged Go1 of
``sim.go1``) plugs in beside the disc trackers of ``sim.robot`` as one more entry. Every scene
offers ``model``, ``data``, ``robot_body``, ``pose``, ``velocity``, ``lidar_height``,
``in_collision()`` and ``fallen()``; every controller ``step(twist)`` for one control period.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ocr_vn.spec import ControlBox
from sim.go1 import Go1Scene
from sim.locomotion import Go1Controller
from sim.robot import TRACKERS, Tracker
from sim.scene import Scene, SceneSpec


@dataclass(frozen=True)
class LowLevelPolicy:
    """One low-level policy.

    Attributes:
        build_scene: ``SceneSpec`` -> the compiled scene the policy drives.
        make_controller: (scene, control_period s) -> an object with ``step(twist)``, where twist
            is (2,) (v m/s, w rad/s), advancing the physics by one control period.
        box: the twists the policy really tracks, which the planner and the filter's QP are given
            (it must lie inside the model's box); None: the model's whole box.
    """

    build_scene: Callable[[SceneSpec], Any]
    make_controller: Callable[[Any, float], Any]
    box: ControlBox | None = None


def _disc_tracker(name: str) -> LowLevelPolicy:
    def controller(scene: Scene, control_period: float) -> Tracker:
        return Tracker(scene, name, control_period)

    return LowLevelPolicy(Scene.build, controller)


POLICIES: dict[str, LowLevelPolicy] = {
    **{name: _disc_tracker(name) for name in TRACKERS},
    # the legged robot: its MuJoCo Playground model needs `pip install --no-deps playground==0.2.0`
    # it tracks every v <= 1 m/s at every |w| <= 2 rad/s (faster only straight; sim.locomotion)
    "go1": LowLevelPolicy(Go1Scene.build, Go1Controller, ControlBox(v=(0.0, 1.0), w=(-2.0, 2.0))),
}


def policy(name: str) -> LowLevelPolicy:
    """The policy registered as ``name``; a ValueError lists the available ones."""
    if name not in POLICIES:
        raise ValueError(f"policy {name!r} not found; available: {sorted(POLICIES)}")
    return POLICIES[name]
