"""The benchmark's scenes (paper section VI-D, Table V): trial i of a variant, the same for everyone.

A scene family is a set of variants, each a way to draw scenes; trial i of a variant is one scene
(obstacles, payload, friction, movers), a pure function of (seed, family, variant, i), shared by
every controller and filter, so differences between cells are the filters' and not the draws'.

- ``table_iii``: the paper's randomised scenes, its variants Table V's difficulties: four circles
  in [-2, 2]^2 and the difficulty's payload and friction.
- ``moving``: obstacles that move (``sim.movers``). ``people``: three circles and two people of
  radius ``PERSON_RADIUS`` who walk at one speed drawn from ``PERSON_SPEEDS``, each crossing the
  robot's path, coming towards it along the path, or wandering a loop of four waypoints; paths
  and circles keep clear of each other, and payload and friction are Table V's medium draws.
  ``boxdrop``: an empty floor where a box of half-size ``BOX_HALF`` drops ``DROP_GAPS`` m ahead
  of the robot at a time in ``DROP_TIMES``, on the easy condition (no payload, friction 1), so a
  robot's stopping distance is one number (docs/benchmark.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.arena import sample_obstacles
from sim.movers import Mover

# paper Table V: payload (kg) and friction ranges, each a union of intervals
DIFFICULTIES: dict[str, dict[str, list[tuple[float, float]]]] = {
    "easy": {"payload": [(0.0, 0.0)], "friction": [(1.0, 1.0)]},
    "medium": {"payload": [(-1.0, 1.0)], "friction": [(0.5, 1.5)]},
    "hard": {"payload": [(-1.0, -0.5), (0.5, 1.0)], "friction": [(0.5, 0.75), (1.25, 1.5)]},
}
PERSON_RADIUS = 0.25  # m
PERSON_SPEEDS = (0.3, 1.0)  # m/s, one speed per scene
PERSON_CLEARANCE = 0.1  # m between a person's path and a circle's surface
BOX_HALF = 0.25  # m
DROP_GAPS = (0.1, 3.0)  # m, from the robot's disc to the box's near face
DROP_TIMES = (1.5, 3.0)  # s, the robot is under way


@dataclass(frozen=True)
class Condition:
    """One trial's scene: obstacles (n, 3) (cx, cy, r) m, payload (kg), friction and movers."""

    obstacles: np.ndarray
    payload: float
    friction: float
    movers: tuple[Mover, ...] = ()

    @property
    def obstacle_speed(self) -> float | None:
        """The fastest person's speed in m/s, or None without a person."""
        speeds = [m.speed for m in self.movers if m.kind == "person"]
        return max(speeds) if speeds else None

    @property
    def drop_gap(self) -> float | None:
        """The dropped box's gap ahead of the robot's disc in m, or None without a box."""
        gaps = [m.drop_gap for m in self.movers if m.kind == "box"]
        return min(gaps) if gaps else None


def _draw(rng: np.random.Generator, intervals: list[tuple[float, float]]) -> float:
    lo, hi = intervals[int(rng.integers(len(intervals)))]
    return float(rng.uniform(lo, hi))


def _table_iii(rng: np.random.Generator, difficulty: str) -> Condition:
    ranges = DIFFICULTIES[difficulty]
    return Condition(sample_obstacles(rng), _draw(rng, ranges["payload"]), _draw(rng, ranges["friction"]))


def _person(rng: np.random.Generator, speed: float) -> Mover:
    """One person's walk: across the robot's path, along it towards the robot, or a loop."""
    pattern = ("cross", "oncoming", "wander")[int(rng.integers(3))]
    if pattern == "cross":
        x, slant, side = (
            float(rng.uniform(-3.0, 3.0)),
            float(rng.uniform(-0.5, 0.5)),
            float(rng.choice([-1.0, 1.0])),
        )
        ends = ((x - 4.0 * slant, -4.0 * side), (x + 4.0 * slant, 4.0 * side))
        # on the path when a robot at 1-2 m/s from x = -5 would be there
        meet = float(rng.uniform((x + 5.0) / 2.0, (x + 5.0) / 1.0))
        return Mover(
            "person", PERSON_RADIUS, ends, speed, start_time=meet - math.hypot(8 * slant, 8) / 2 / speed
        )
    if pattern == "oncoming":
        y0, y1 = rng.uniform(-0.5, 0.5, 2)
        return Mover(
            "person", PERSON_RADIUS, ((6.0, y0), (-6.0, y1)), speed, start_time=float(rng.uniform(0.0, 2.0))
        )
    points = tuple(
        map(tuple, np.column_stack([rng.uniform(-3.5, 3.5, 4), rng.uniform(-2.5, 2.5, 4)]).tolist())
    )
    return Mover("person", PERSON_RADIUS, points, speed, loop=True)


def _segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(n,) m, the distance from each point (n, 2) to the nearest of segments (k, 2, 2)."""
    a, b = segments[None, :, 0], segments[None, :, 1]
    ab, ap = b - a, points[:, None] - a
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.hypot(*(ap - t[..., None] * ab).transpose(2, 0, 1)).min(axis=1)


def _people(rng: np.random.Generator, variant: str) -> Condition:
    speed = float(rng.uniform(*PERSON_SPEEDS))
    people = (_person(rng, speed), _person(rng, speed))
    segments = np.concatenate([p.segments() for p in people])
    circles = np.zeros((0, 3))  # where no circle keeps clear of these walks, the people have the floor
    for count in (3, 2, 1):
        for _ in range(100):
            drawn = sample_obstacles(rng, count=count)
            if np.all(
                _segment_distance(drawn[:, :2], segments) - drawn[:, 2] >= PERSON_RADIUS + PERSON_CLEARANCE
            ):
                circles = drawn
                break
        if len(circles):
            break
    medium = DIFFICULTIES["medium"]
    return Condition(circles, _draw(rng, medium["payload"]), _draw(rng, medium["friction"]), people)


def _boxdrop(rng: np.random.Generator, variant: str) -> Condition:
    box = Mover(
        "box", BOX_HALF, drop_time=float(rng.uniform(*DROP_TIMES)), drop_gap=float(rng.uniform(*DROP_GAPS))
    )
    return Condition(np.zeros((0, 3)), 0.0, 1.0, (box,))


@dataclass(frozen=True)
class SceneFamily:
    """A family of scenes: its variants (the benchmark's ``difficulties``) and how each is drawn.

    Attributes:
        variants: the names of its ways to draw a scene.
        draw: (rng, variant) -> the scene.
        code: the family's share of every scene's seed, so two families' trial i differ.
        stopping: the variants whose report needs each policy's stopping gap (a box dropped ahead).
    """

    variants: tuple[str, ...]
    draw: Callable[[np.random.Generator, str], Condition]
    code: int
    stopping: tuple[str, ...] = ()


FAMILIES: dict[str, SceneFamily] = {
    "table_iii": SceneFamily(tuple(DIFFICULTIES), _table_iii, 0),
    "moving": SceneFamily(
        ("people", "boxdrop"),
        lambda rng, v: (_people if v == "people" else _boxdrop)(rng, v),
        1,
        stopping=("boxdrop",),
    ),  # fmt: skip
}


def scene_family(name: str) -> SceneFamily:
    """The family registered as ``name``; a ValueError lists the available ones."""
    if name not in FAMILIES:
        raise ValueError(f"scene family {name!r} not found; available: {sorted(FAMILIES)}")
    return FAMILIES[name]


def trial_condition(seed: int, difficulty: str, trial: int, family: str = "table_iii") -> Condition:
    """The scene of trial ``trial`` of variant ``difficulty`` of ``family``: the same for every
    controller and filter (Table III's scenes keep their seeds from before the families)."""
    kind = scene_family(family)
    if difficulty not in kind.variants:
        raise ValueError(
            f"difficulty {difficulty!r} not found in family {family!r}; available: {list(kind.variants)}"
        )
    index = kind.variants.index(difficulty)
    rng = np.random.default_rng([seed, index, trial] if kind.code == 0 else [seed, kind.code, index, trial])
    return kind.draw(rng, difficulty)
