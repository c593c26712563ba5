"""Benchmark of the oracle's exact grids, the floor of a cold benchmark's time.

A cold benchmark solves one 71 x 71 x 36 grid per scene and lattice bound. This script solves
the grids of real benchmark scenes (``trial_condition``, bounds on the oracle's 3 x 3 lattice)
with the bit-for-bit solve the grid store uses and with the oracle's fused one
(``BRTSolver(fused=True)``), each in fresh processes, alone and with ``--workers`` processes
solving at once (as benchmark workers do), and prints the seconds per grid (median and range over
the processes' solves, the compile excluded) and how far the fused grids are from the exact ones.

Usage: ``python bench/bench_oracle.py [--scenes 4] [--difficulties easy medium hard] [--workers 1 2]``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import platform
import time

import numpy as np

DIFFICULTIES = ("easy", "medium", "hard")
BOUNDS = ((0.5, 1.0), (1.0, 2.0), (0.0, 1.0))  # lattice points the benchmark's oracle reads most


def problems(scenes: int, difficulties: tuple[str, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(obstacles, bound) of ``scenes`` scenes per difficulty, each with every bound of ``BOUNDS``."""
    from sim.benchmark.conditions import trial_condition
    from sim.benchmark.spec import BenchmarkSpec

    seed = BenchmarkSpec.seed
    return [
        (trial_condition(seed, difficulty, trial).obstacles, np.array(bound))
        for difficulty in difficulties
        for trial in range(scenes)
        for bound in BOUNDS
    ]


def solve_all(
    fused: bool, scenes: int, difficulties: tuple[str, ...], start: multiprocessing.Barrier
) -> tuple[np.ndarray, np.ndarray]:
    """Seconds per solve (n,) and the values (n, 71, 71, 36) of ``problems``, after one compile."""
    from data.environments import Environment
    from data.settings import SolverSpec
    from data.solve import BRTSolver
    from ocr_vn.spec import DeploymentSpec
    from sim.filters.grids import ORACLE_GRID

    spec = DeploymentSpec()
    solver = BRTSolver(ORACLE_GRID, spec.control, SolverSpec(), spec.robot_radius, fused)
    cases = problems(scenes, difficulties)
    solver.solve(Environment(*cases[0]))  # the compile
    start.wait()  # the processes solve together
    seconds, values = [], []
    for obstacles, bound in cases:
        begin = time.perf_counter()
        values.append(solver.solve(Environment(obstacles, bound)).value)
        seconds.append(time.perf_counter() - begin)
    return np.array(seconds), np.stack(values)


def run(
    fused: bool, scenes: int, difficulties: tuple[str, ...], workers: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``solve_all`` in ``workers`` fresh processes at once."""
    context = multiprocessing.get_context("spawn")
    with multiprocessing.Manager() as manager:
        start = manager.Barrier(workers)
        with context.Pool(workers) as pool:
            return pool.starmap(solve_all, [(fused, scenes, difficulties, start)] * workers)


def cpu_name() -> str:
    """The CPU's model name from /proc/cpuinfo (the machine's architecture where there is none)."""
    try:
        with open("/proc/cpuinfo") as info:
            return next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=4, help="scenes per difficulty (x 3 bounds each)")
    parser.add_argument("--difficulties", nargs="+", default=list(DIFFICULTIES), choices=DIFFICULTIES)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="processes solving at once")
    args = parser.parse_args()
    difficulties = tuple(args.difficulties)
    print(f"machine: {cpu_name()}, {multiprocessing.cpu_count()} CPU cores")
    print(f"{len(problems(args.scenes, difficulties))} grids per process, 71 x 71 x 36, bounds {BOUNDS}")
    print(f"{'solve':8} {'workers':>7} {'s/grid median':>13} {'range':>15}")
    values = {}
    for workers in args.workers:
        for fused in (False, True):
            results = run(fused, args.scenes, difficulties, workers)
            seconds = np.concatenate([s for s, _ in results])
            values[fused] = results[0][1]
            name = "fused" if fused else "exact"
            print(
                f"{name:8} {workers:>7} {np.median(seconds):>13.3f} "
                f"{seconds.min():>7.3f}-{seconds.max():.3f}",
                flush=True,
            )
    difference = np.abs(values[True] - values[False])
    signs = np.mean((values[True] > 0) != (values[False] > 0))
    print(
        f"fused - exact: max |dV| {difference.max() * 1e3:.2f} mm, mean {difference.mean() * 1e6:.1f} um, "
        f"sign changes {signs:.1e} of the nodes"
    )


if __name__ == "__main__":
    main()
