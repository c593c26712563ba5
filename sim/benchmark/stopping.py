"""How far a robot travels from its top speed before it stands: what a dropped box must leave it.

``stopping_distance`` drives a low-level policy at the top of its box on an empty floor (no
payload, friction 1, as the box drop's scenes), commands a stop and measures the distance until it
crawls (under the stall detector's 0.05 m/s). The filter first sees the box at the next scan, up to
one scan period after the drop, so the gap a box must leave is that period's travel at top speed
plus the braking distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocr_vn.runtime import StallDetector
from ocr_vn.spec import DeploymentSpec
from sim.robots import policy_kind
from sim.types import EpisodeSpec


@dataclass(frozen=True)
class Stopping:
    """One policy's stop from its top speed.

    Attributes:
        speed: m/s, the speed it was driving at when told to stop.
        braking: m, the distance from the stop command to a crawl.
        reaction: m, one scan period at that speed (the latest a box is seen).
    """

    speed: float
    braking: float
    reaction: float

    @property
    def gap(self) -> float:
        """The least gap ahead of the disc that a box must leave, in m: reaction plus braking."""
        return self.reaction + self.braking


def stopping_distance(
    policy: str, drive_time: float = 4.0, control_period: float = 0.02, scan_period: float = 0.1
) -> Stopping:
    """The stop of ``policy`` after ``drive_time`` s at the top of its box (straight ahead)."""
    kind = policy_kind(policy)
    box = DeploymentSpec().control if kind.box is None else kind.box
    spec = EpisodeSpec(np.zeros((0, 3)), policy=policy, start=(0.0, 0.0, 0.0), control_period=control_period)
    scene = kind.build_scene(kind.arena(spec))
    controller = kind.make_controller(scene, control_period)
    for _ in range(round(drive_time / control_period)):
        controller.step(np.array([box.v[1], 0.0]))
    speed, start = float(np.hypot(*scene.velocity[:2])), scene.pose[:2]
    crawl = StallDetector().speed
    for _ in range(round(10.0 / control_period)):
        controller.step(np.zeros(2))
        if np.hypot(*scene.velocity[:2]) < crawl:
            break
    return Stopping(speed, float(np.hypot(*(scene.pose[:2] - start))), speed * scan_period)
