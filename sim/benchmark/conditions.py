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
- ``maze`` (paper Table IV, section VII-A): a walled room of 14 x 8 m with a baffle from each long
  wall that ends 0.8-1.5 m from the straight line to the goal and two circles, one on that line,
  ``MAZE_PASSAGE`` apart; ``slippery`` adds a patch of low
  friction (``SLIPPERY``) over the 2 m before that circle. Payload 0 and friction 1 otherwise.
- ``indoor``: ``turns``, a corridor of two sharp turns (Fig. 7 a); ``deadend``, a pocket of walls
  that opens towards the start on the straight line to the goal (Fig. 7 b); ``corridor``, a
  narrow corridor (``CORRIDOR_WIDTHS``) with four turns, two doorways and a crate (section VII-B5).
- ``push``: Table III's medium scenes (trial i is its trial i) with two impulses across the
  robot's heading (Fig. 1 f); its variants share every draw but the impulses' size
  (``IMPULSES``), so ``none`` is those scenes unpushed.
- ``rough``: Table III's medium scenes (trial i is its trial i) on a floor of round bumps up to
  ``BUMP_HEIGHT`` (Fig. 1 d, i, j; a legged robot's), beside the same scenes on a flat floor.
- ``dynamics`` (paper Fig. 5): Table III's medium scenes (trial i is its trial i) at each cell of
  a grid of payloads (``GRID_PAYLOADS``) and frictions (``GRID_FRICTIONS``) in place of their
  drawn ones; a variant is named by its cell (``grid_variant``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from sim.arena import box_clearance, sample_obstacles
from sim.benchmark import layouts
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
SLIPPERY = (0.15, 0.25)  # the maze's oiled patch: friction mu, one draw per scene
TURN_WIDTHS = (1.6, 2.2)  # m between the walls' faces
CORRIDOR_WIDTHS = (1.0, 2.0)  # m
DOOR_OPENINGS = (0.9, 1.2)  # m, a doorway's opening (no narrower than the corridor)
IMPULSES = {"none": (0.0, 0.0), "light": (2.0, 6.0), "heavy": (12.0, 24.0)}  # N s, uniform in the range
PUSH_TIMES = ((1.0, 3.0), (3.5, 6.0))  # s, the first and the second push
BUMP_HEIGHT = 0.03  # m, the rough floor's highest bumps
MAZE_PASSAGE = 1.2  # m, the least gap between the maze's circles and walls
CAP = 0.7  # m, from a corridor's end points (start, goal) to its end walls
GRID_PAYLOADS = (-1.0, -0.5, 0.0, 0.5, 1.0)  # kg, Table V's range
GRID_FRICTIONS = (0.5, 0.75, 1.0, 1.25, 1.5)


def grid_variant(payload: float, friction: float) -> str:
    """The ``dynamics`` family's name of one cell, e.g. ``payload-0.5_friction0.75``."""
    return f"payload{payload:+.1f}_friction{friction:.2f}"


GRID_CELLS = {grid_variant(p, f): (p, f) for p in GRID_PAYLOADS for f in GRID_FRICTIONS}


@dataclass(frozen=True)
class Condition:
    """One trial's scene: obstacles (n, 3) (cx, cy, r) m, payload (kg), friction and movers, and
    where the hand-designed families need them the start pose and goal, box obstacles, floor
    patches, a rough floor and pushes (as ``sim.types.EpisodeSpec`` takes them)."""

    obstacles: np.ndarray
    payload: float
    friction: float
    movers: tuple[Mover, ...] = ()
    start: tuple[float, float, float] = (-5.0, 0.0, 0.0)
    goal: tuple[float, float] = (5.0, 0.0)
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    patches: tuple[tuple[float, float, float, float, float], ...] = ()
    bumps: float = 0.0
    bumps_seed: int = 0
    pushes: tuple[tuple[float, float], ...] = ()

    def episode_fields(self) -> dict[str, Any]:
        """The scene's fields of a ``sim.types.EpisodeSpec`` (its keyword arguments)."""
        return {field.name: getattr(self, field.name) for field in fields(self)}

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


def _clear_of(circles: np.ndarray, boxes: list, gap: float) -> bool:
    """Whether every circle's surface keeps ``gap`` m from every box and every other circle."""
    if np.any(box_clearance(circles[:, :2], np.array(boxes)) - circles[:, 2] < gap):
        return False
    return all(
        math.hypot(*(a[:2] - b[:2])) - a[2] - b[2] >= gap
        for i, a in enumerate(circles)
        for b in circles[i + 1 :]
    )


def _maze(rng: np.random.Generator, variant: str) -> Condition:
    for _ in range(1000):
        xa, tip_a = rng.uniform(-2.8, -2.0), rng.uniform(0.8, 1.5)
        xb, tip_b = rng.uniform(1.5, 2.3), rng.uniform(-1.5, -0.8)
        boxes = [
            *layouts.room((-7.0, 7.0), (-4.0, 4.0)),
            layouts.wall((xa, tip_a), (xa, 4.0)),
            layouts.wall((xb, -4.0), (xb, tip_b)),
        ]
        circles = np.array(
            [
                [rng.uniform(-0.8, 0.6), rng.uniform(-0.5, 0.5), rng.uniform(0.3, 0.6)],
                [rng.uniform(3.2, 3.8), rng.uniform(0.6, 1.6), rng.uniform(0.2, 0.4)],
            ]
        )
        mu = float(rng.uniform(*SLIPPERY))
        if _clear_of(circles, boxes, MAZE_PASSAGE):
            break
    else:
        raise ValueError(f"no maze layout keeps its passages {MAZE_PASSAGE} m wide in 1000 draws")
    cx, cy, r = circles[0]
    patches = ((float(cx - r - 1.0), 0.0, 1.0, 1.5, mu),) if variant == "slippery" else ()
    return Condition(circles, 0.0, 1.0, boxes=tuple(boxes), patches=patches)


def _turns(rng: np.random.Generator) -> Condition:
    x1, y1, side = rng.uniform(-2.5, -0.5), rng.uniform(2.5, 3.5), float(rng.choice([-1.0, 1.0]))
    path = [(-5.0, 0.0), (x1, 0.0), (x1, side * y1), (4.5, side * y1)]
    boxes = layouts.corridor(path, float(rng.uniform(*TURN_WIDTHS)), CAP)
    return Condition(np.zeros((0, 3)), 0.0, 1.0, goal=(4.5, side * float(y1)), boxes=tuple(boxes))


def _deadend(rng: np.random.Generator) -> Condition:
    back, half, depth = rng.uniform(0.0, 1.5), rng.uniform(1.0, 1.6), rng.uniform(1.5, 2.5)
    centre = rng.uniform(-0.4, 0.4)
    top, bottom = centre + half, centre - half
    boxes = [
        layouts.wall((back, bottom), (back, top)),
        layouts.wall((back - depth, top), (back, top)),
        layouts.wall((back - depth, bottom), (back, bottom)),
    ]
    circle = np.array([[rng.uniform(back + 1.2, 3.8), rng.uniform(-1.5, 1.5), rng.uniform(0.2, 0.5)]])
    if not _clear_of(circle, boxes, 0.8):
        circle = np.zeros((0, 3))
    return Condition(circle, 0.0, 1.0, boxes=tuple(boxes))


def _corridor(rng: np.random.Generator) -> Condition:
    x1, x2 = rng.uniform(-3.0, -2.0), rng.uniform(1.5, 2.5)
    y1, side = rng.uniform(1.5, 2.5), float(rng.choice([-1.0, 1.0]))
    width = float(rng.uniform(*CORRIDOR_WIDTHS))
    path = [(-5.0, 0.0), (x1, 0.0), (x1, side * y1), (x2, side * y1), (x2, 0.0), (5.0, 0.0)]
    boxes = layouts.corridor(path, width, CAP)
    opening = lambda: min(width, float(rng.uniform(*DOOR_OPENINGS)))  # noqa: E731
    first, middle = x1 + 5.0, x2 - x1  # m, the lengths of the legs with a doorway
    boxes += layouts.doorway(path, width, 0, float(rng.uniform(1.0, first - 0.6)), opening())
    boxes += layouts.doorway(path, width, 2, float(rng.uniform(1.0, middle - 1.0)), opening())
    crate = 0.2  # m, half-size, against one wall of the last leg where it leaves 0.9 m to pass
    if width - 2 * crate >= 0.9:
        wall_side = float(rng.choice([-1.0, 1.0]))
        boxes.append((float(rng.uniform(x2 + 0.8, 4.0)), wall_side * (width / 2 - crate), crate, crate))
    return Condition(np.zeros((0, 3)), 0.0, 1.0, boxes=tuple(boxes))


def _indoor(rng: np.random.Generator, variant: str) -> Condition:
    return {"turns": _turns, "deadend": _deadend, "corridor": _corridor}[variant](rng)


def _push(rng: np.random.Generator, variant: str, scene: Condition) -> Condition:
    lo, hi = IMPULSES[variant]
    draws = [(rng.uniform(*times), rng.uniform(), rng.choice([-1.0, 1.0])) for times in PUSH_TIMES]
    pushes = tuple((float(t), float(sign * (lo + u * (hi - lo)))) for t, u, sign in draws) if hi > 0 else ()
    return replace(scene, pushes=pushes)


def _rough(rng: np.random.Generator, variant: str, scene: Condition) -> Condition:
    seed = int(rng.integers(2**31))
    return replace(scene, bumps=BUMP_HEIGHT if variant == "bumps" else 0.0, bumps_seed=seed)


def _dynamics(rng: np.random.Generator, variant: str, scene: Condition) -> Condition:
    payload, friction = GRID_CELLS[variant]
    return replace(scene, payload=payload, friction=friction)


@dataclass(frozen=True)
class SceneFamily:
    """A family of scenes: its variants (the benchmark's ``difficulties``) and how each is drawn.

    Attributes:
        variants: the names of its ways to draw a scene.
        draw: (rng, variant) -> the scene.
        code: the family's share of every scene's seed, so two families' trial i differ.
        stopping: the variants whose report needs each policy's stopping gap (a box dropped ahead).
        paired: whether trial i of every variant draws from one generator (the variants then share
            every draw that the variant does not change, so their cells compare paired scenes).
        base: a Table III difficulty whose trial i each scene adds to (``draw`` then takes it as a
            third argument), so the family's cells compare with Table III's on the same scenes.
    """

    variants: tuple[str, ...]
    draw: Callable[..., Condition]
    code: int
    stopping: tuple[str, ...] = ()
    paired: bool = False
    base: str | None = None


FAMILIES: dict[str, SceneFamily] = {
    "table_iii": SceneFamily(tuple(DIFFICULTIES), _table_iii, 0),
    "moving": SceneFamily(
        ("people", "boxdrop"),
        lambda rng, v: (_people if v == "people" else _boxdrop)(rng, v),
        1,
        stopping=("boxdrop",),
    ),  # fmt: skip
    "maze": SceneFamily(("normal", "slippery"), _maze, 2, paired=True),
    "indoor": SceneFamily(("turns", "deadend", "corridor"), _indoor, 3),
    "push": SceneFamily(tuple(IMPULSES), _push, 4, paired=True, base="medium"),
    "rough": SceneFamily(("flat", "bumps"), _rough, 5, paired=True, base="medium"),
    "dynamics": SceneFamily(tuple(GRID_CELLS), _dynamics, 6, paired=True, base="medium"),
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
    if kind.code == 0:
        key = [seed, index, trial]
    else:
        key = [seed, kind.code, trial] if kind.paired else [seed, kind.code, index, trial]
    rng = np.random.default_rng(key)
    if kind.base is not None:
        return kind.draw(rng, difficulty, trial_condition(seed, kind.base, trial))
    return kind.draw(rng, difficulty)
