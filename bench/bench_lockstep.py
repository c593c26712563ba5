"""Benchmark of episodes in lockstep: the lockstep runner against one episode after another.

The same benchmark episodes (a slice of scenes x controllers x filters) run both ways in this
process on one thread, alternately, ``--repeats`` times: episodes per second and simulated
seconds per wall-clock second, and a profile of each: wall-clock ms per simulated second in
physics (the low-level controller with its MuJoCo steps), LiDAR, network, estimator, QP,
planner and the rest (glue: the episode's own Python, the filters' logic, building scenes).
The profile wraps those functions with timers (about a microsecond per call, counted in the
category it wraps). Every lockstep result is checked equal to its serial one (outcome,
duration, trajectory) before any figure is printed.

Usage: ``python bench/bench_lockstep.py [--trials 20] [--filters none cbf] [--model ...]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as a benchmark worker has

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import ocr_vn.runtime.filter  # noqa: E402
import sim.filters.cbf  # noqa: E402
from ocr_vn.runtime import DisturbanceEstimator, ValueFunction  # noqa: E402
from sim.benchmark.conditions import trial_condition  # noqa: E402
from sim.benchmark.lockstep import run_lockstep  # noqa: E402
from sim.benchmark.spec import BenchmarkSpec  # noqa: E402
from sim.episode import run_episode  # noqa: E402
from sim.filters.grids import OracleGrids  # noqa: E402
from sim.lidar import MujocoLidar  # noqa: E402
from sim.planners import CollisionSeeker, NaiveGoalSeeker, PredictiveSampling  # noqa: E402
from sim.robots.disc import Tracker  # noqa: E402
from sim.robots.go1.trot import Go1Controller  # noqa: E402

CATEGORIES = ("physics", "LiDAR", "network", "estimator", "QP", "planner")
spent: dict[str, float] = defaultdict(float)
_inside = [False]  # a timed call inside another counts once


def timed(category: str, function):
    def wrapper(*args, **kwargs):
        if _inside[0]:
            return function(*args, **kwargs)
        _inside[0], start = True, time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            spent[category] += time.perf_counter() - start
            _inside[0] = False

    return wrapper


def instrument() -> None:
    """Wraps the functions of each category (both engines go through the same ones)."""
    Tracker.step_many = classmethod(timed("physics", Tracker.step_many.__func__))
    Go1Controller.step = timed("physics", Go1Controller.step)  # its step_many calls it
    MujocoLidar.scan = timed("LiDAR", MujocoLidar.scan)
    ValueFunction.__call__ = timed("network", ValueFunction.__call__)
    DisturbanceEstimator.update = timed("estimator", DisturbanceEstimator.update)
    ocr_vn.runtime.filter.solve_one_robot = timed("QP", ocr_vn.runtime.filter.solve_one_robot)
    sim.filters.cbf.solve_halfspace_qp = timed("QP", sim.filters.cbf.solve_halfspace_qp)
    for planner in (PredictiveSampling, NaiveGoalSeeker, CollisionSeeker):
        planner.__call__ = timed("planner", planner.__call__)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--trials", type=int, default=20, help="scenes")
    parser.add_argument("--difficulty", default="hard")
    parser.add_argument("--planners", nargs="+", default=["PS", "NVE", "HMN"])
    parser.add_argument("--policies", nargs="+", default=["agile"])
    parser.add_argument("--filters", nargs="+", default=["none", "cbf"])
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--lockstep-scenes", type=int, default=8, help="scenes per lockstep batch")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--no-profile", action="store_true", help="time without the profile's timers")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, one thread"
    )
    settings = BenchmarkSpec(
        onnx=str(args.model), output_dir="unused", difficulties=(args.difficulty,),
        planners=tuple(args.planners), policies=tuple(args.policies), filters=tuple(args.filters),
        timeout=args.timeout,
    )  # fmt: skip
    value_function = (
        ValueFunction.load(args.model, threads=1, batch_invariant=True) if settings.needs_model else None
    )
    scenes = [
        list(settings.episodes(trial_condition(settings.seed, args.difficulty, i), i))
        for i in range(args.trials)
    ]
    specs = [spec for scene in scenes for spec in scene]
    size = args.lockstep_scenes
    batches = [[s for scene in scenes[i : i + size] for s in scene] for i in range(0, len(scenes), size)]
    grids = OracleGrids()  # solved once, before the clocks run, for the oracles
    if any(f.startswith("oracle") for f in args.filters):
        run_lockstep(specs, value_function, grids)
    if not args.no_profile:
        instrument()
    engines = {
        "serial": lambda: [run_episode(spec, value_function, grids) for spec in specs],
        "lockstep": lambda: [r for batch in batches for r in run_lockstep(batch, value_function, grids)],
    }
    print(
        f"{len(specs)} episodes: {args.trials} {args.difficulty} scenes x {args.planners} x "
        f"{args.policies} x {args.filters}, timeout {args.timeout} s; lockstep batches of {size} scenes"
    )
    rates: dict[str, list[float]] = defaultdict(list)
    profiles: dict[str, dict[str, float]] = {}
    results = {}
    for repeat in range(args.repeats):
        for name, run in engines.items():
            spent.clear()
            start = time.perf_counter()
            results[name] = run()
            wall = time.perf_counter() - start
            simulated = sum(r.duration for r in results[name])
            rates[name].append(len(specs) / wall)
            profiles[name] = {
                **spent,
                "glue": wall - sum(spent.values()),
                "simulated": simulated,
                "wall": wall,
            }
            print(
                f"  run {repeat + 1} {name:8}: {wall:7.1f} s, {len(specs) / wall:6.2f} episodes/s, "
                f"{simulated / wall:6.1f}x real time"
            )
        for a, b in zip(results["serial"], results["lockstep"], strict=True):
            assert (a.outcome, a.duration) == (b.outcome, b.duration) and np.array_equal(a.poses, b.poses)
    print("  lockstep equal to serial: every outcome, duration and trajectory, bit for bit")
    speedups = np.array(rates["lockstep"]) / np.array(rates["serial"])
    print(
        f"speed-up (lockstep / serial episodes per second): {np.median(speedups):.2f}x "
        f"(runs: {', '.join(f'{s:.2f}x' for s in speedups)})"
    )
    if not args.no_profile:
        print("profile of the last run, ms of wall-clock time per simulated second:")
        print("  engine    " + " ".join(f"{c:>9}" for c in (*CATEGORIES, "glue", "total")))
        for name, profile in profiles.items():
            per = {k: 1e3 * v / profile["simulated"] for k, v in profile.items()}
            row = " ".join(f"{per.get(c, 0.0):9.2f}" for c in (*CATEGORIES, "glue", "wall"))
            print(f"  {name:9} {row}")


if __name__ == "__main__":
    main()
