"""Benchmark of training-pair sampling: batches streamed from the grid store.

Assembles batches of the paper's shape (10 environments x 10 origins x 500 states = 50,000 pairs)
from a grid store in one process, as one DataLoader worker would, and prints pairs per second,
the time per batch and where that time goes. Environments come from a warm cache, as in a long
run; the cost of loading one environment file is printed separately.

Usage: ``python bench/bench_pairs.py [--grids artifacts/grids] [--batches 20]``; the store must
exist (``make data``; ``python -m data.generate experiment=smoke`` for a quick look).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from data.datamodule import GridCache, PairStream, collate
from data.geometry import render_scan
from data.pairs import PairSampler, SamplingSpec
from data.store import GridStore


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grids", type=Path, default=Path("artifacts/grids"))
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--environments", type=int, default=10, help="E per batch")
    parser.add_argument("--origins", type=int, default=10, help="O per environment")
    parser.add_argument("--states", type=int, default=500, help="S per origin")
    args = parser.parse_args()

    store = GridStore(args.grids / "train")
    spec = SamplingSpec(origins_per_environment=args.origins, states_per_origin=args.states)
    sampler = PairSampler(store.spec.grid, store.spec.environments.robot_radius, spec)
    cache = GridCache(store, capacity=len(store))
    start = time.perf_counter()
    for index in store.indices[:20]:
        cache[index]
    load_ms = (time.perf_counter() - start) / min(20, len(store)) * 1e3

    rng = np.random.default_rng(0)
    parts = {"origins": 0.0, "scans": 0.0, "states": 0.0, "labels": 0.0, "collate": 0.0}
    batch_seconds = []
    for _ in range(args.batches):
        batch_start = time.perf_counter()
        pairs = []
        for index in rng.choice(store.indices[:20], size=args.environments, replace=False):
            environment = cache[int(index)]
            t0 = time.perf_counter()
            origins = sampler.sample_origins(environment, rng)
            t1 = time.perf_counter()
            scans = render_scan(origins, environment.obstacles, spec.lidar)
            t2 = time.perf_counter()
            states = sampler.sample_states(environment, origins, scans, rng)
            t3 = time.perf_counter()
            pairs.append(sampler.label(environment, origins, scans, states))
            t4 = time.perf_counter()
            for name, seconds in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=False):
                parts[name] += seconds
        t5 = time.perf_counter()
        collate(pairs)
        parts["collate"] += time.perf_counter() - t5
        batch_seconds.append(time.perf_counter() - batch_start)

    pairs_per_batch = args.environments * spec.pairs_per_environment
    median = float(np.median(batch_seconds))
    print(f"machine: {platform.machine()}, Python {platform.python_version()}")
    print(f"store {args.grids}, grid {store.spec.grid.shape}")
    shape = f"{args.environments} x {args.origins} x {args.states}"
    print(f"batch {shape} = {pairs_per_batch} pairs, {args.batches} batches")
    print(f"  time per batch (median): {median * 1e3:.1f} ms")
    print(f"  pairs per second per worker: {pairs_per_batch / median / 1e6:.2f} M")
    total = sum(parts.values())
    print("  share of time: " + ", ".join(f"{k} {v / total:.0%}" for k, v in parts.items()))
    print(f"  loading and preparing one environment file: {load_ms:.1f} ms")
    stream = PairStream(store.root, spec, args.environments, batches=args.batches, seed=0)
    start = time.perf_counter()
    count = sum(1 for _ in stream)
    cold_ms = (time.perf_counter() - start) / count * 1e3
    print(f"  PairStream end to end, cold cache: {cold_ms:.1f} ms per batch")


if __name__ == "__main__":
    main()
