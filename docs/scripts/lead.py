"""Benchmark trials of OCR run without the filter's lead and with the low-level policy's, side by side.

The lead matters for the robots that follow a command late: the Go1's trots and the disc's
lagging ``smooth`` tracker.

    python docs/scripts/lead.py docs/figures/go1_lead.png --cases go1_slow:easy:12 go1_slow:medium:1
    python docs/scripts/lead.py docs/figures/disc_lead.png --cases smooth:hard:3 smooth:medium:13

Each case names a benchmark scene (seed 0) as ``policy:difficulty:trial``; each run lasts up to
``--timeout`` seconds. Reads the exported network at ``--onnx``. For each trial (a row of the
figure): both paths over the obstacles, the value the filter read against its level, and the
robot's clearance over time. Prints each run's outcome and writes the PNG (default
``docs/figures/go1_lead.png``).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ocr_vn.runtime import ValueFunction
from sim import robots
from sim.benchmark.conditions import trial_condition
from sim.episode import run_episode
from sim.types import EpisodeResult, EpisodeSpec

FIGURE = Path(__file__).resolve().parents[1] / "figures" / "go1_lead.png"


def without_lead(spec: EpisodeSpec, value_function: ValueFunction) -> EpisodeResult:
    """The episode with its policy's lead set to 0."""
    kind = robots.POLICIES[spec.policy]
    robots.POLICIES[spec.policy] = replace(kind, lead=0.0)
    try:
        return run_episode(spec, value_function)
    finally:
        robots.POLICIES[spec.policy] = kind


def draw(axes, spec: EpisodeSpec, runs: dict[str, EpisodeResult], title: str) -> None:
    """The paths, V against delta and the clearance of the runs, on three axes."""
    path, value, clearance = axes
    for cx, cy, r in spec.obstacles:
        path.add_patch(Circle((cx, cy), r, color="0.6"))
    path.plot(*spec.goal, "g*", ms=10)
    for label, result in runs.items():
        t = np.arange(len(result.active)) * spec.control_period
        text = f"{label}: {result.outcome} at {result.duration:.1f} s"
        (line,) = path.plot(*result.poses[:, :2].T, "-", lw=1, label=text)
        path.plot(*result.poses[-1, :2], "x", color=line.get_color())
        value.plot(t, [r.value for r in result.records], lw=0.7, color=line.get_color(), label=label)
        clearance.plot(t, result.clearance, lw=0.8, color=line.get_color(), label=label)
    path.set_aspect("equal")
    path.set_xlim(-6, 6)
    path.set_ylim(-4, 4)
    path.legend(fontsize=7, loc="lower left")
    path.set_title(title, fontsize=9)
    value.axhline(next(iter(runs.values())).records[0].delta, color="k", ls="--", lw=0.8, label="delta")
    value.set_ylim(-0.3, 2.0)
    value.set_ylabel("V_psi read by the filter (m)")
    value.legend(fontsize=7, loc="upper right")
    clearance.axhline(0.0, color="r", lw=0.8)
    clearance.set_ylim(-0.1, 2.0)
    clearance.set_ylabel("clearance (m)")
    clearance.set_xlabel("s")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figure", type=Path, nargs="?", default=FIGURE, help="the PNG (default: %(default)s)")
    parser.add_argument("--cases", nargs="+", default=["go1_slow:easy:12", "go1_slow:medium:1"],
                        help="policy:difficulty:trial of the benchmark's scenes (seed 0)")  # fmt: skip
    parser.add_argument("--planner", default="NVE")
    parser.add_argument("--onnx", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--timeout", type=float, default=60.0, help="s per run, the benchmark's default")
    args = parser.parse_args(argv)
    value_function = ValueFunction.load(args.onnx, threads=1, batch_invariant=True)
    fig = Figure(figsize=(14, 4.2 * len(args.cases)), layout="constrained")
    grid = fig.subplots(len(args.cases), 3, squeeze=False)
    for row, case in zip(grid, args.cases, strict=True):
        policy, difficulty, trial = case.split(":")
        condition = trial_condition(0, difficulty, int(trial))
        spec = EpisodeSpec(
            condition.obstacles, payload=condition.payload, friction=condition.friction,
            planner=args.planner, policy=policy, filter="ocr", timeout=args.timeout, seed=int(trial),
        )  # fmt: skip
        lead = robots.POLICIES[policy].lead
        runs = {
            "no lead": without_lead(spec, value_function),
            f"lead {lead:g} s": run_episode(spec, value_function),
        }
        for label, result in runs.items():
            print(f"{case} {label}: {result.outcome} at {result.duration:.1f} s")
        title = (f"{policy}, OCR, {args.planner}, {difficulty} scene {trial} (payload "
                 f"{condition.payload:+.2f} kg, friction {condition.friction:.2f})")  # fmt: skip
        draw(row, spec, runs, title)
    fig.savefig(args.figure, dpi=100)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
