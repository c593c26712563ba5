"""Obstacles that move (docs/benchmark.md): people who walk, and a box dropped in front of the robot.

A ``Mover`` is part of a scene, drawn with it (``sim.benchmark.conditions``), so its motion is
fixed by the scene and not by the robot: a person walks a polyline at a constant speed from a
start time (standing at its first point before, at its last after; a ``loop`` walks on around
the closed polygon); the box stays hidden under the floor until its drop time and then stands
``drop_gap`` m in front of the robot's disc, square to its heading, where a person would put it.
The drop is the one place where the robot enters: where it is at the drop time.

In MuJoCo each mover is a mocap body with one geom in the obstacle group, so the LiDAR's rays hit
it and its contacts with the robot are collisions like any other. ``SceneMovers`` places them at
each control step (``mocap_pos`` and ``mocap_quat``, then ``mj_kinematics`` so that the next scan
sees them): within a control period a mover holds its place, a step of at most 2 cm at 1 m/s and
50 Hz.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import mujoco
import numpy as np

KINDS = ("person", "box")
HIDDEN_Z = -10.0  # m: where the box waits, below the floor, out of every ray and contact


@dataclass(frozen=True)
class Mover:
    """One moving obstacle.

    Attributes:
        kind: "person" (an upright cylinder of radius ``size``) or "box" (a square box of half-size
            ``size``).
        size: m, the person's radius or the box's half-size.
        waypoints: (k, 2) m, the person's path (a box: unused, empty).
        speed: m/s, along the path.
        start_time: s, when the person sets off (may be negative: already under way at t = 0).
        loop: whether the path closes (back to its first point) and repeats.
        drop_time: s, when the box appears.
        drop_gap: m, the box's near face's distance ahead of the robot's disc at the drop.
    """

    kind: str
    size: float
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float = 0.0
    start_time: float = 0.0
    loop: bool = False
    drop_time: float = 0.0
    drop_gap: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"mover kind {self.kind!r} not found; available: {KINDS}")
        if not self.size > 0:
            raise ValueError(f"a mover's size must be a positive length in m, got {self.size}")
        if self.kind == "person" and (len(self.waypoints) < 1 or not self.speed >= 0):
            raise ValueError(
                f"a person needs waypoints and a speed >= 0 m/s, got {len(self.waypoints)} points "
                f"and {self.speed}"
            )
        if self.kind == "box" and not (self.drop_gap >= 0 and self.drop_time >= 0):
            raise ValueError(
                f"a box needs drop_time >= 0 s and drop_gap >= 0 m, got {self.drop_time} and {self.drop_gap}"
            )

    def position(self, t: float) -> np.ndarray:
        """(2,) m, where a person is at time ``t`` s."""
        return np.array(Walk(self).at(t))

    def path(self) -> np.ndarray:
        """(k, 2) m, the points a person walks through in order (a loop's first again at its end)."""
        points = np.asarray(self.waypoints, dtype=float).reshape(-1, 2)
        return np.vstack([points, points[:1]]) if self.loop else points

    def segments(self) -> np.ndarray:
        """(k - 1, 2, 2) m, the straight pieces of a person's path (with the closing one of a loop)."""
        points = self.path()
        return np.stack([points[:-1], points[1:]], axis=1)


class Walk:
    """A person's path, measured once, for its position at every control step (scalar math: a
    step's two lookups cost microseconds, against tens for the array path's)."""

    def __init__(self, mover: Mover):
        points = mover.path()
        self.points = points.tolist()
        self.ends = np.cumsum(np.hypot(*np.diff(points, axis=0).T)).tolist()
        self.total = self.ends[-1] if self.ends else 0.0
        self.speed, self.start, self.loop = float(mover.speed), float(mover.start_time), mover.loop

    def at(self, t: float) -> tuple[float, float]:
        """(x, y) m at time ``t`` s."""
        if self.total == 0:
            return tuple(self.points[0])
        s = self.speed * max(t - self.start, 0.0)
        s = s % self.total if self.loop else min(s, self.total)
        i = min(bisect.bisect_right(self.ends, s), len(self.ends) - 1)
        begin = self.ends[i - 1] if i else 0.0
        length = self.ends[i] - begin
        into = (s - begin) / length if length > 0 else 0.0
        (x0, y0), (x1, y1) = self.points[i], self.points[i + 1]
        return x0 + into * (x1 - x0), y0 + into * (y1 - y0)


def drop_place(mover: Mover, robot_pose: np.ndarray, robot_radius: float) -> np.ndarray:
    """(3,) (x m, y m, yaw rad), where the box lands: ``drop_gap`` ahead of the robot's disc at
    ``robot_pose``, square to its heading."""
    x, y, yaw = (float(v) for v in robot_pose)
    ahead = robot_radius + mover.drop_gap + mover.size
    return np.array([x + ahead * math.cos(yaw), y + ahead * math.sin(yaw), yaw])


def mover_names(movers: tuple[Mover, ...]) -> list[str]:
    """The MuJoCo body and geom names of the movers, as every scene builder writes them."""
    return [f"mover{i}" for i in range(len(movers))]


def box_distance(points: np.ndarray, place: np.ndarray, half: float) -> np.ndarray:
    """(T,) m, the distance from points (T, 2) to a square of half-size ``half`` at ``place`` (3,)
    (x, y, yaw); negative inside (the largest of the two axis gaps)."""
    c, s = math.cos(place[2]), math.sin(place[2])
    d = np.asarray(points, dtype=float) - place[:2]
    local = np.abs(np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])) - half
    outside = np.hypot(np.maximum(local[:, 0], 0), np.maximum(local[:, 1], 0))
    return np.where((local <= 0).all(axis=1), local.max(axis=1), outside)


def mover_clearance(
    positions: np.ndarray, states: np.ndarray, movers: tuple[Mover, ...], robot_radius: float
) -> np.ndarray:
    """(T,) m, the robot disc's distance to the nearest mover at each step (+inf with none shown).

    Args:
        positions: (T, 2) the robot's positions (m).
        states: (T, m, 3) each mover's (x, y, yaw) at that step, NaN while hidden.
        movers: the m movers.
        robot_radius: m.
    """
    nearest = np.full(len(positions), np.inf)
    for j, mover in enumerate(movers):
        shown = np.isfinite(states[:, j, 0])
        if not shown.any():
            continue
        if mover.kind == "person":
            gap = np.hypot(*(positions[shown] - states[shown, j, :2]).T) - mover.size
        else:  # a box does not move once dropped: one place
            gap = box_distance(positions[shown], states[np.flatnonzero(shown)[0], j], mover.size)
        nearest[shown] = np.minimum(nearest[shown], gap - robot_radius)
    return nearest


class SceneMovers:
    """The movers of one compiled scene, placed at each control step.

    Args:
        model, data: the scene's (its movers are the mocap bodies ``mover_names(movers)``).
        movers: the scene's movers.
        robot_radius: m, the disc a box is dropped in front of.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, movers: tuple[Mover, ...], robot_radius: float
    ):
        self.model, self.data, self.movers = model, data, movers
        self.robot_radius = float(robot_radius)
        bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in mover_names(movers)]
        if any(b < 0 or model.body_mocapid[b] < 0 for b in bodies):
            raise ValueError(f"the scene lacks the mocap bodies of its movers {mover_names(movers)}")
        self._slots = [int(model.body_mocapid[b]) for b in bodies]
        self._walks = [Walk(m) if m.kind == "person" else None for m in movers]
        self._dropped: dict[int, np.ndarray] = {}
        self.states = np.full((len(movers), 3), np.nan)  # (m, 3) x, y, yaw of each mover now; NaN hidden

    def place(self, t: float, robot_pose: np.ndarray) -> np.ndarray:
        """Moves every mover to where it is at time ``t`` s (a box due by then drops in front of
        ``robot_pose`` (3,), the true pose) and updates the frames the LiDAR reads; returns a copy
        of ``states``."""
        for j, (mover, walk) in enumerate(zip(self.movers, self._walks, strict=True)):
            if walk is not None:
                self.states[j] = (*walk.at(t), 0.0)
            elif j in self._dropped or t >= mover.drop_time:
                if j not in self._dropped:
                    self._dropped[j] = drop_place(mover, robot_pose, self.robot_radius)
                self.states[j] = self._dropped[j]
        _set_mocap(self.data, self._slots, self.states)
        mujoco.mj_kinematics(self.model, self.data)
        return self.states.copy()

    @staticmethod
    def show(
        model: mujoco.MjModel, data: mujoco.MjData, movers: tuple[Mover, ...], states: np.ndarray
    ) -> None:
        """Puts the movers of a replayed scene at recorded ``states`` (m, 3) (NaN: hidden); the
        caller updates the frames."""
        slots = [model.body(name).mocapid[0] for name in mover_names(movers)]
        _set_mocap(data, slots, np.asarray(states))


def _set_mocap(data: mujoco.MjData, slots: list[int], states: np.ndarray) -> None:
    """Each mover's mocap body at its state (x, y, yaw) of ``states`` (m, 3), or under the floor
    where the state is NaN (hidden)."""
    for slot, (x, y, yaw) in zip(slots, states.tolist(), strict=True):
        if not math.isfinite(x):
            data.mocap_pos[slot] = (0.0, 0.0, HIDDEN_Z)
            continue
        data.mocap_pos[slot] = (x, y, 0.0)
        data.mocap_quat[slot] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
