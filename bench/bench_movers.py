"""Benchmark of moving obstacles in lockstep: what placing the movers costs an episode.

The same Table III scenes run in lockstep three ways, alternately, ``--repeats`` times: as they
are; with two people walking a loop far outside the arena (``FAR``), whom no ray and no contact
ever meets; and with two circles of their size standing there instead. Every episode's trajectory
is checked equal across the three before any figure is printed. Movers against standing circles is
the motion's own cost (placing the movers and ``mj_kinematics`` at every control step, the
clearance against them); against the bare scenes it adds what any two more obstacles cost (the
LiDAR's rays and the collision test meet two more geoms). The bound on either is 1.3x.

Usage: ``python bench/bench_movers.py [--trials 16] [--filters none ocr] [--policies agile go1]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as a benchmark worker has

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ocr_vn.runtime import ValueFunction  # noqa: E402
from sim.benchmark.conditions import trial_condition  # noqa: E402
from sim.benchmark.lockstep import run_lockstep  # noqa: E402
from sim.benchmark.spec import BenchmarkSpec  # noqa: E402
from sim.movers import Mover  # noqa: E402

FAR = ((30.0, 30.0), (34.0, 30.0), (34.0, 34.0))  # m: a loop no ray (10 m) reaches


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--trials", type=int, default=16, help="scenes")
    parser.add_argument("--planners", nargs="+", default=["PS", "NVE"])
    parser.add_argument("--policies", nargs="+", default=["agile"])
    parser.add_argument("--filters", nargs="+", default=["none", "ocr"])
    parser.add_argument("--timeout", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    settings = BenchmarkSpec(
        onnx=str(args.model), output_dir="unused", difficulties=("medium",), planners=tuple(args.planners),
        policies=tuple(args.policies), filters=tuple(args.filters), timeout=args.timeout,
    )  # fmt: skip
    value_function = (
        ValueFunction.load(args.model, threads=1, batch_invariant=True) if settings.needs_model else None
    )
    static = [s for i in range(args.trials) for s in settings.episodes(trial_condition(0, "medium", i), i)]
    people = tuple(Mover("person", 0.25, FAR, speed=1.0, loop=True) for _ in range(2))
    moving = [replace(s, movers=people) for s in static]
    circles = np.array([[*FAR[0], 0.25], [*FAR[0], 0.25]])
    standing = [replace(s, obstacles=np.concatenate([s.obstacles, circles])) for s in static]
    runs = {"static": static, "standing": standing, "movers": moving}
    print(
        f"{len(static)} episodes a run, one thread: {args.trials} medium scenes x {args.planners} x "
        f"{args.policies} x {args.filters}"
    )
    for specs in runs.values():  # warm: compiled code, caches
        run_lockstep(specs[:4], value_function)
    walls: dict[str, list[float]] = {name: [] for name in runs}
    for repeat in range(args.repeats):
        results = {}
        for name, specs in runs.items():
            start = time.perf_counter()
            results[name] = run_lockstep(specs, value_function)
            walls[name].append(time.perf_counter() - start)
        for name in ("standing", "movers"):
            for a, b in zip(results["static"], results[name], strict=True):
                if a.outcome != b.outcome or not np.array_equal(a.poses, b.poses):
                    raise AssertionError(f"an episode moved differently {name}: the comparison is void")
        simulated = sum(r.duration for r in results["static"])
        print(
            f"  run {repeat + 1}: "
            + ", ".join(f"{name} {walls[name][-1]:5.1f} s" for name in runs)
            + f" ({simulated:.0f} simulated s each)"
        )
    best = {name: min(values) for name, values in walls.items()}
    print(
        f"best of {args.repeats}: movers cost {best['movers'] / best['standing']:.2f}x the same scenes with "
        f"two standing circles instead, {best['movers'] / best['static']:.2f}x the bare scenes (bound 1.3x)"
    )


if __name__ == "__main__":
    main()
