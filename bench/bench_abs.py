"""Benchmark of the ABS baseline: the training environment's speed and the two networks' latency.

- ``AgileDiscEnv``: decisions per second of one environment (each 0.1 s of the disc in MuJoCo,
  five control steps), resets included, under uniform random actions; the PPO run's throughput is
  about this times the worker processes, less the updates;
- ``AgilePolicy``: one call at a decision (the features and one ONNX Runtime query) and one
  between decisions (the twist estimate only);
- ``ReachAvoidFilter``: one decision that passes the nominal (one query), and one recovery
  search (the threshold set out of reach, so every step of the search runs).

Usage: ``python bench/bench_abs.py [--abs-dir docs/results/reference/abs] [--decisions 2000]``;
the reference folder is the committed baseline, ``artifacts/abs`` what ``python -m
sim.abs_baseline`` trains.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as a benchmark worker has

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from timing import latency, timed  # noqa: E402

from ocr_vn.spec import DeploymentSpec  # noqa: E402
from sim.abs_baseline.env import AgileDiscEnv  # noqa: E402
from sim.abs_baseline.runtime import AgilePolicy, ReachAvoidFilter  # noqa: E402
from sim.types import Observation  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--abs-dir", type=Path, default=Path("docs/results/reference/abs"))
    parser.add_argument("--decisions", type=int, default=2000, help="environment decisions timed")
    parser.add_argument("--repeats", type=int, default=2000, help="calls timed per network figure")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    env, rng = AgileDiscEnv(), np.random.default_rng(0)
    env.reset()
    for _ in range(50):  # compiles the tracker's kernel before the clock starts
        env.step(rng.uniform(-1, 1, 2))
    env.reset()
    start, resets = time.perf_counter(), 0
    for _ in range(args.decisions):
        _, _, terminal, truncated, _ = env.step(rng.uniform(-1, 1, 2))
        if terminal or truncated:
            env.reset()
            resets += 1
    seconds = time.perf_counter() - start
    print(
        f"AgileDiscEnv: {args.decisions / seconds:8.0f} decisions/s ({resets} resets among {args.decisions})"
    )

    box, goal = DeploymentSpec().control, np.array([5.0, 0.0])
    scan = rng.uniform(0.5, 10.0, 100)
    pose = np.array([-1.0, 0.2, 0.1])
    policy = AgilePolicy(args.abs_dir, goal, box, 0.02, hold=1)
    print(f"AgilePolicy, a decision:           {latency(timed(lambda: policy(pose, scan), args.repeats))}")
    holding = AgilePolicy(args.abs_dir, goal, box, 0.02, hold=10**9)
    holding(pose, scan)
    print(f"AgilePolicy, between decisions:    {latency(timed(lambda: holding(pose, scan), args.repeats))}")
    seen = Observation(np.zeros(3), scan, 0.0, pose, None)
    nominal = np.array([1.5, -0.5])
    passing = ReachAvoidFilter(args.abs_dir, goal, box, 0.02, -np.inf, 10, 0.2)
    print(
        f"ReachAvoidFilter, passing:         {latency(timed(lambda: passing(nominal, seen), args.repeats))}"
    )
    searching = ReachAvoidFilter(args.abs_dir, goal, box, 0.02, np.inf, 10, 0.2)
    search = timed(lambda: searching(nominal, seen), max(args.repeats // 10, 1), warmup=5)
    print(f"ReachAvoidFilter, a 10-step search: {latency(search)}")


if __name__ == "__main__":
    main()
