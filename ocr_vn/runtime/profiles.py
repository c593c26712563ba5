"""Robot profiles: what the filter must know of the low-level policy that follows its twists.

A profile is the box of twists the policy really tracks (the filter's QP keeps to it; None: the
model's whole box) and its lead, how late it follows a new command (the filter reads the value
that far ahead, ``MotionLead``). The simulator's policies (``sim.robots.POLICIES``) and the robot
node (``python -m ocr_node --profile go1``) read the same entries, so a deployed node runs with
what the benchmark measured. The LiDAR layout and the robot's radius are not here: the exported
model's contract carries them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocr_vn.spec import ControlBox


@dataclass(frozen=True)
class RobotProfile:
    """One low-level policy as the filter sees it.

    Attributes:
        box: the twists it tracks (m/s, rad/s), inside the model's box; None: the model's box.
        lead: s, how far ahead of the observed pose the filter reads the value.
    """

    box: ControlBox | None
    lead: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lead) and self.lead >= 0):
            raise ValueError(f"a profile's lead must be a time >= 0 in s, got {self.lead}")


PROFILES: dict[str, RobotProfile] = {
    # the disc's trackers: `agile` follows at once; `smooth` through a 0.25 s first-order lag, read
    # 0.2 s ahead (chosen on disc scenes 0-39 among 0.1, 0.2 and 0.4 s; docs/decisions/lead.md)
    "agile": RobotProfile(None, 0.0),
    "smooth": RobotProfile(None, 0.2),
    # the Go1's trots (sim.robots.go1.trot.tracked_box of TROT and SLOW_TROT), which answer a
    # reversed command about half a second late: their rate limits and the trunk's yaw lag
    "go1": RobotProfile(ControlBox(v=(0.0, 1.0), w=(-2.0, 2.0)), 0.5),
    "go1_slow": RobotProfile(ControlBox(v=(0.0, 0.8), w=(-1.5, 1.5)), 0.5),
}


def robot_profile(name: str) -> RobotProfile:
    """The profile called ``name``; a ValueError lists the available ones."""
    if name not in PROFILES:
        raise ValueError(f"robot profile {name!r} not found; available: {sorted(PROFILES)}")
    return PROFILES[name]
