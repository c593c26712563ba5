"""Walls for the hand-designed scene families (``sim.benchmark.conditions``): corridors along a
path of axis-aligned legs, their doorways, and the boxes that close a room or a pocket.

Every box is (cx, cy, hx, hy) m, axis-aligned, as ``sim.arena.SceneSpec.boxes`` takes it.
"""

from __future__ import annotations

import numpy as np

Box = tuple[float, float, float, float]
THICKNESS = 0.2  # m, every wall's thickness


def wall(a: tuple[float, float], b: tuple[float, float], thickness: float = THICKNESS) -> Box:
    """The box of an axis-aligned wall whose centre line runs from ``a`` to ``b`` (m), reaching half
    its thickness past both ends so that two walls meeting at a corner close it."""
    (ax, ay), (bx, by) = a, b
    if ax != bx and ay != by:
        raise ValueError(f"a wall runs along x or y, got {a} -> {b}")
    t = thickness / 2
    return (
        float((ax + bx) / 2),
        float((ay + by) / 2),
        float(abs(bx - ax) / 2 + t),
        float(abs(by - ay) / 2 + t),
    )


def _directions(points: np.ndarray) -> np.ndarray:
    legs = np.diff(points, axis=0)
    lengths = np.abs(legs).sum(axis=1)
    if np.any(lengths <= 0) or np.any((legs != 0).sum(axis=1) != 1):
        raise ValueError(
            f"a corridor's legs run along x or y and are not empty, got points {points.tolist()}"
        )
    return legs / lengths[:, None]


def corridor(points: list[tuple[float, float]], width: float, cap: float) -> list[Box]:
    """The walls of a corridor ``width`` m wide (between the walls' faces) whose centre line runs
    through ``points`` (axis-aligned legs, turns of 90 degrees), closed by end walls whose centre
    lines lie ``cap`` m behind the first point and beyond the last (their faces half a
    ``THICKNESS`` nearer)."""
    p = np.asarray(points, dtype=float)
    d = _directions(p)
    p[0], p[-1] = p[0] - cap * d[0], p[-1] + cap * d[-1]
    normals = np.column_stack([-d[:, 1], d[:, 0]])  # each leg's left
    offset = width / 2 + THICKNESS / 2  # from the centre line to a wall's centre line
    corners = np.concatenate([normals[:1], normals[:-1] + normals[1:], normals[-1:]])
    boxes = []
    for side in (1.0, -1.0):
        line = p + side * offset * corners
        boxes += [wall(tuple(line[i]), tuple(line[i + 1])) for i in range(len(line) - 1)]
    for end, normal in ((p[0], normals[0]), (p[-1], normals[-1])):
        boxes.append(wall(tuple(end + offset * normal), tuple(end - offset * normal)))
    return boxes


def doorway(
    points: list[tuple[float, float]], width: float, leg: int, along: float, opening: float
) -> list[Box]:
    """The two jambs of a doorway ``opening`` m wide across leg ``leg`` of ``corridor(points, width)``,
    ``along`` m from the leg's start; none when the opening is as wide as the corridor."""
    if opening >= width:
        return []
    p = np.asarray(points, dtype=float)
    d = _directions(p)[leg]
    normal, centre = np.array([-d[1], d[0]]), p[leg] + along * d
    depth = (width - opening) / 2  # each jamb reaches this far in from its wall
    half_along, half_across = THICKNESS / 2, depth / 2
    boxes = []
    for side in (1.0, -1.0):
        cx, cy = centre + side * (opening / 2 + depth / 2) * normal
        hx, hy = (half_along, half_across) if d[0] != 0 else (half_across, half_along)
        boxes.append((float(cx), float(cy), hx, hy))
    return boxes


def room(x: tuple[float, float], y: tuple[float, float]) -> list[Box]:
    """The four walls whose inner faces bound the rectangle ``x`` x ``y`` (m)."""
    (x0, x1), (y0, y1), t = x, y, THICKNESS / 2
    return [
        wall((x0 - t, y0 - t), (x0 - t, y1 + t)),
        wall((x1 + t, y0 - t), (x1 + t, y1 + t)),
        wall((x0 - t, y0 - t), (x1 + t, y0 - t)),
        wall((x0 - t, y1 + t), (x1 + t, y1 + t)),
    ]
