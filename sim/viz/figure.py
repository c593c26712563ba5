"""The episode figure: a top-down view in the style of the paper's Fig. 4."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from sim.types import EpisodeResult, EpisodeSpec


def plot_episode(spec: EpisodeSpec, result: EpisodeResult, path: Path) -> None:
    """Top-down view in the style of the paper's Fig. 4: green where nominal, red where filtered."""
    fig = Figure(figsize=(8, 4.5))
    ax = fig.subplots()
    for cx, cy, r in np.asarray(spec.obstacles):
        ax.add_patch(Circle((cx, cy), r, color="0.4"))
        ax.add_patch(Circle((cx, cy), r + spec.robot_radius, fill=False, ls=":", color="0.4"))
    xy = result.poses[:, :2]
    for i in range(len(xy) - 1):
        ax.plot(xy[i : i + 2, 0], xy[i : i + 2, 1], color="r" if result.active[i] else "g", lw=2)
    ax.plot(*spec.start[:2], "ko")
    ax.add_patch(Circle(spec.goal, spec.goal_radius, fill=False, color="b"))
    ax.set_aspect("equal")
    ax.set_xlim(-6, 6)
    ax.set_ylim(-3.5, 3.5)
    ax.set_title(
        f"{spec.planner}/{spec.policy} + {spec.filter}: {result.outcome} in {result.duration:.1f} s, "
        f"r_bar {result.metrics['r_bar']:.2f}"
    )
    fig.savefig(path, dpi=120)
