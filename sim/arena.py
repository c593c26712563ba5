"""The arena every robot runs in (docs/benchmark.md): obstacles, walls, heights, and how scenes are drawn.

``SceneSpec`` is what a scene is built from, whatever the robot: the circles, the boxes (walls and
crates, axis-aligned), the optional square of walls, the movers (``sim.movers``), the floor's
friction and its low-friction patches, the bumps of a rough floor, the payload, the start pose, the
physics step and the two heights that drawings need (the obstacles' and the LiDAR's). The robots' own builders
(``sim.robots.disc``, ``sim.robots.go1``) turn it into MuJoCo models; the video and the log read
its heights, so a Go1 episode is drawn with its 1 m obstacles and its LiDAR at trunk height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.movers import Mover, mover_names

OBSTACLE_GROUP, ROBOT_GROUP = 1, 2  # MuJoCo geom groups: the LiDAR sees only OBSTACLE_GROUP
WALL_THICKNESS = 0.1  # m
DISC_HEIGHT = 0.3  # m, the disc robot's and its obstacles' cylinder height


@dataclass(frozen=True)
class SceneSpec:
    """One scene.

    Attributes:
        obstacles: (n, 3) circles (cx, cy, r) in m.
        robot_radius: m, the disc of the failure function and the clearance.
        payload: kg added to the robot's mass (may be negative, as in the paper's Table V).
        friction: the floor's friction coefficient mu.
        start: (3,) initial pose (m, m, rad).
        timestep: physics step (s).
        walls: half-size (m) of a square arena closed by walls, or None for an open floor.
        obstacle_height: m, the height of the obstacle cylinders and walls.
        lidar_height: m, the LiDAR's scan plane at rest (a legged robot's bobs with its trunk).
        movers: the obstacles that move (``sim.movers.Mover``), as tall as the standing ones.
        boxes: axis-aligned box obstacles (cx, cy, hx, hy) m (walls, crates), as tall as the circles.
        patches: floor patches of their own friction (cx, cy, hx, hy, mu), e.g. a slippery tarp;
            where they overlap the floor's ``friction`` gives way to theirs.
        bumps: m, the height of a rough floor's bumps (0: flat), for a legged robot only;
            bumps_seed draws their pattern.
    """

    obstacles: np.ndarray
    robot_radius: float = 0.3
    payload: float = 0.0
    friction: float = 1.0
    start: tuple[float, float, float] = (-5.0, 0.0, 0.0)
    timestep: float = 0.002
    walls: float | None = None
    obstacle_height: float = DISC_HEIGHT
    lidar_height: float = DISC_HEIGHT / 2
    movers: tuple[Mover, ...] = ()
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    patches: tuple[tuple[float, float, float, float, float], ...] = ()
    bumps: float = 0.0
    bumps_seed: int = 0

    def __post_init__(self) -> None:
        for name, width in (("boxes", 4), ("patches", 5)):
            for row in getattr(self, name):
                if len(row) != width or not all(math.isfinite(v) for v in row) or min(row[2:4]) <= 0:
                    raise ValueError(
                        f"{name} rows are (cx, cy, hx, hy{', mu' if width == 5 else ''}) with positive "
                        f"half-sizes, got {tuple(row)}"
                    )
        for row in self.patches:
            if not row[4] > 0:
                raise ValueError(f"a floor patch's friction must be positive, got {row[4]} in {tuple(row)}")
        if not (math.isfinite(self.bumps) and self.bumps >= 0):
            raise ValueError(f"bumps must be a height >= 0 in m, got {self.bumps}")

    @property
    def circles(self) -> list[list[float]]:
        """The obstacles as a list of [cx, cy, r] (m), floats."""
        return np.asarray(self.obstacles, dtype=float).reshape(-1, 3).tolist()

    def wall_boxes(self) -> list[tuple[float, float, float, float]]:
        """Every box obstacle (centre x, centre y, half-size x, half-size y), m: the square of walls
        (if any), then ``boxes``.

        The square's inner faces lie at +-``walls``; each of its walls is ``WALL_THICKNESS`` thick
        and the east and west walls reach over the corners.
        """
        boxes = [tuple(float(v) for v in b) for b in self.boxes]
        if self.walls is None:
            return boxes
        a, t = float(self.walls), WALL_THICKNESS / 2
        east, west = (a + t, 0.0, t, a + 2 * t), (-a - t, 0.0, t, a + 2 * t)
        return [east, west, (0.0, a + t, a, t), (0.0, -a - t, a, t), *boxes]

    def obstacle_names(self) -> list[str]:
        """The MuJoCo geom names of the obstacles, walls and movers, as every scene builder writes them."""
        names = [f"obstacle{i}" for i in range(len(self.circles))]
        return names + [f"wall{i}" for i in range(len(self.wall_boxes()))] + mover_names(self.movers)

    def mover_geoms(self, height: float) -> list[tuple[str, str, tuple[float, float, float]]]:
        """(name, MuJoCo geom type, size) of each mover's geom, ``height`` m tall, centred on its
        mocap body's origin raised by half its height."""
        return [
            (name, "cylinder", (m.size, height / 2, 0.0))
            if m.kind == "person"
            else (name, "box", (m.size, m.size, height / 2))
            for name, m in zip(mover_names(self.movers), self.movers, strict=True)
        ]


def sample_obstacles(
    rng: np.random.Generator,
    count: int = 4,
    center_range: float = 2.0,
    radius_range: tuple[float, float] = (0.1, 1.0),
    min_gap: float = 0.8,
    max_tries: int = 1000,
) -> np.ndarray:
    """(count, 3) circles with centres uniform in [-c, c]^2 and radii uniform (docs/benchmark.md).

    Any two circles keep ``min_gap`` m between their surfaces (by rejection), so that a robot of
    0.3 m radius can pass between them and a path to the goal exists.
    """
    circles: list[np.ndarray] = []
    for _ in range(max_tries):
        candidate = np.array([*rng.uniform(-center_range, center_range, 2), rng.uniform(*radius_range)])
        if all(np.hypot(*(candidate[:2] - c[:2])) - candidate[2] - c[2] >= min_gap for c in circles):
            circles.append(candidate)
            if len(circles) == count:
                return np.array(circles)
    raise ValueError(
        f"could not place {count} obstacles {min_gap} m apart in [-{center_range}, {center_range}]^2"
    )


def box_clearance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(T,) m, the distance from points (T, 2) to the nearest of the axis-aligned boxes (k, 4)
    (cx, cy, hx, hy), negative inside one (the largest of the two axis gaps); +inf without boxes."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if not len(boxes):
        return np.full(len(points), np.inf)
    gaps = np.abs(points[:, None, :] - boxes[None, :, :2]) - boxes[None, :, 2:]  # (T, k, 2)
    outside = np.hypot(np.maximum(gaps[..., 0], 0.0), np.maximum(gaps[..., 1], 0.0))
    inside = (gaps <= 0).all(axis=-1)
    return np.where(inside, gaps.max(axis=-1), outside).min(axis=1)
