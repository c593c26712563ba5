"""One benchmark trial of the Go1 under the oracle filter at two yaw-rate limits of its trot.

The trot's default limit and another, side by side: whether a slow turn leaves the robot stopped
before an obstacle.

    python docs/scripts/go1_deadlock.py [docs/figures/go1_deadlock.png] \
        --difficulty medium --trial 0 --planner NVE

Runs the benchmark's scene (seed 0, ``--difficulty``, ``--trial``) in MuJoCo twice, once per
``--yaw-accel`` limit, for up to ``--timeout`` seconds each; the oracle solves the scene's exact
value grids itself, so no artifacts are read. For each run: the path over the obstacles (where
the robot stops), the oracle's value V at the true pose against its margin, the disturbance bound
(the raw estimate, paper eq. 13-14, and the lattice value the oracle reads) and, over the last
``--window`` seconds, the filter's commanded yaw rate against the one the trunk achieves. Prints
each run's outcome and writes the PNG (default ``docs/figures/go1_deadlock.png``).
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ocr_vn.runtime import DisturbanceEstimator
from ocr_vn.spec import DeploymentSpec
from sim.benchmark.conditions import trial_condition
from sim.episode import run_episode
from sim.filters.grids import OracleGrids
from sim.robots.go1 import trot
from sim.types import EpisodeResult, EpisodeSpec

FIGURE = Path(__file__).resolve().parents[1] / "figures" / "go1_deadlock.png"


def raw_bounds(result: EpisodeResult, control_period: float) -> np.ndarray:
    """(T, 2) the estimator's bound before clipping, replayed from the recorded poses and twists."""
    spec = DeploymentSpec()
    estimator = DisturbanceEstimator(control_period, np.zeros(2), np.asarray(spec.disturbance_hi))
    out, previous = [], None
    for pose, twist in zip(result.poses, result.applied, strict=True):
        estimate = estimator.update(pose, previous)
        previous = twist
        out.append(estimate.raw if estimate.ready else (np.nan, np.nan))
    return np.array(out)


def run(spec: EpisodeSpec, yaw_accel: float, grids: OracleGrids) -> EpisodeResult:
    """The episode with the trot's yaw-rate limit set to ``yaw_accel`` (rad/s^2), its oracle reading
    ``grids`` (the runs of one scene share them: each grid is solved once)."""
    original = trot.GaitSpec
    trot.GaitSpec = functools.partial(original, yaw_accel=yaw_accel)
    try:
        return run_episode(spec, grids=grids)
    finally:
        trot.GaitSpec = original


def draw(axes, spec: EpisodeSpec, result: EpisodeResult, label: str) -> None:
    """The path, V against the margin, and the bounds of one run, on three axes."""
    dt = spec.control_period
    t = np.arange(len(result.active)) * dt
    path, value, bound = axes
    for cx, cy, r in spec.obstacles:
        path.add_patch(Circle((cx, cy), r, color="0.6"))
    path.plot(*result.poses[:, :2].T, "-", lw=1)
    path.plot(*result.poses[-1, :2], "rx")
    path.plot(*spec.goal, "g*", ms=10)
    path.set_aspect("equal")
    path.set_xlim(-6, 6)
    path.set_ylim(-4, 4)
    path.set_title(f"{label}: {result.outcome} at {result.duration:.0f} s", fontsize=9)
    values = np.array([r.value for r in result.records])
    value.plot(t[: len(values)], values, lw=0.8, label="V at the true pose")
    value.axhline(result.records[0].delta, color="k", ls="--", lw=0.8, label="oracle margin")
    value.set_ylim(-0.2, 1.5)
    value.set_ylabel("m")
    value.legend(fontsize=7, loc="upper right")
    raw = raw_bounds(result, dt)
    lattice = np.array([r.bound for r in result.records])
    bound.plot(t, raw[:, 1], lw=0.8, label="raw dtheta bound (rad/s)")
    bound.plot(t, raw[:, 0], lw=0.8, label="raw dxy bound (m/s)")
    bound.plot(t[: len(lattice)], lattice[:, 1], "--", lw=0.8, label="oracle's lattice dtheta")
    bound.set_ylim(0, 2.1)
    bound.legend(fontsize=7, loc="upper right")
    bound.set_xlabel("s")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figure", type=Path, nargs="?", default=FIGURE, help="the PNG (default: %(default)s)")
    parser.add_argument("--difficulty", default="medium")
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--planner", default="NVE")
    parser.add_argument("--yaw-accel", type=float, nargs=2, default=(6.0, 20.0), help="rad/s^2, two runs")
    parser.add_argument("--window", type=float, default=4.0, help="s of yaw rate shown at the end")
    parser.add_argument("--timeout", type=float, default=60.0, help="s per run, the benchmark's default")
    args = parser.parse_args(argv)
    condition = trial_condition(0, args.difficulty, args.trial)
    spec = EpisodeSpec(
        condition.obstacles, payload=condition.payload, friction=condition.friction, planner=args.planner,
        policy="go1", filter="oracle", timeout=args.timeout, seed=args.trial,
    )  # fmt: skip
    fig = Figure(figsize=(13, 9), layout="constrained")
    grid = fig.subplots(4, 2)
    grids = OracleGrids()
    for column, yaw_accel in enumerate(args.yaw_accel):
        result = run(spec, yaw_accel, grids)
        label = f"yaw-rate limit {yaw_accel:g} rad/s^2"
        draw(grid[:3, column], spec, result, label)
        dt = spec.control_period
        last = slice(-int(args.window / dt), None)
        t = np.arange(len(result.active))[last] * dt
        yaw_rate = np.gradient(np.unwrap(result.poses[:, 2]), dt)[last]
        grid[3, column].plot(t, result.applied[last, 1], lw=0.8, label="filter's w (rad/s)")
        grid[3, column].plot(t, yaw_rate, lw=0.8, label="trunk's yaw rate")
        grid[3, column].plot(t, result.applied[last, 0], lw=0.8, label="filter's v (m/s)")
        grid[3, column].legend(fontsize=7, loc="upper right")
        grid[3, column].set_xlabel("s")
        print(f"{label}: {result.outcome} at {result.duration:.1f} s")
    fig.suptitle(
        f"Go1, oracle filter, {args.planner}, {args.difficulty} scene {args.trial} "
        f"(payload {condition.payload:+.2f} kg, friction {condition.friction:.2f})"
    )
    fig.savefig(args.figure, dpi=110)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
