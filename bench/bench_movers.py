"""Benchmark of moving obstacles in lockstep: what placing the movers costs an episode.

The same Table III scenes run in lockstep twice, alternately, ``--repeats`` times: as they are, and
with two people walking a loop far outside the arena (``FAR``), whom no ray and no contact ever
meets. Every episode's trajectory is checked equal between the two before any figure is printed, so
the difference in wall-clock time per simulated second is the movers' own cost (their placing and
``mj_kinematics`` at every control step, the clearance against them), the issue's bound being
1.3x a static scene's cost per episode.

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
    print(
        f"{len(static)} episodes a run, one thread: {args.trials} medium scenes x {args.planners} x "
        f"{args.policies} x {args.filters}"
    )
    walls: dict[str, list[float]] = {"static": [], "movers": []}
    for repeat in range(args.repeats):
        results = {}
        for name, specs in (("static", static), ("movers", moving)):
            start = time.perf_counter()
            results[name] = run_lockstep(specs, value_function)
            walls[name].append(time.perf_counter() - start)
        for a, b in zip(results["static"], results["movers"], strict=True):
            if a.outcome != b.outcome or not np.array_equal(a.poses, b.poses):
                raise AssertionError(
                    "an episode moved differently with the far movers: the comparison is void"
                )
        simulated = sum(r.duration for r in results["static"])
        print(
            f"  run {repeat + 1}: static {walls['static'][-1]:6.1f} s, with movers "
            f"{walls['movers'][-1]:6.1f} s ({simulated:.0f} simulated s each)"
        )
    ratio = min(walls["movers"]) / min(walls["static"])
    print(f"best of {args.repeats}: movers cost {ratio:.2f}x a static scene per episode (bound 1.3x)")


if __name__ == "__main__":
    main()
