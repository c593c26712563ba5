"""Benchmark of the MuJoCo deployment harness: simulated seconds per wall-clock second.

Simulated seconds per wall-clock second for full episodes (physics, LiDAR, planner, network and
filter) on one core, for each filter on the same scene. The oracles share one grid cache, as a
benchmark scene does: the first episode that needs a grid pays for its solve, the rest reuse it.

Usage: ``python bench/bench_sim.py [--model artifacts/export/ocr_vn.onnx]`` (``make train`` first).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the target says

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ocr_vn.runtime import ValueFunction  # noqa: E402
from sim.arena import sample_obstacles  # noqa: E402
from sim.episode import run_episode  # noqa: E402
from sim.filters.grids import OracleGrids  # noqa: E402
from sim.types import EpisodeSpec  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--timeout", type=float, default=20.0)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, one thread")
    value_function = ValueFunction.load(args.model, threads=1, batch_invariant=True)
    obstacles = sample_obstacles(np.random.default_rng(0))
    grids = OracleGrids()
    for planner in ("NVE", "PS"):
        for name in ("none", "ocr", "cbf", "oracle", "oracle_fixed"):
            spec = EpisodeSpec(obstacles, planner=planner, filter=name, timeout=args.timeout)
            solves = grids.solves
            start = time.perf_counter()
            result = run_episode(spec, value_function, grids)
            wall = time.perf_counter() - start
            print(
                f"  {planner:3} + {name:12} {result.outcome:9} {result.duration:5.1f} s simulated "
                f"in {wall:5.2f} s: {result.duration / wall:6.1f}x real time "
                f"({grids.solves - solves} grid solves)"
            )


if __name__ == "__main__":
    main()
