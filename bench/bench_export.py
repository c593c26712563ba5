"""Benchmark of the exported model (issue "ONNX export of the calibrated value network").

ONNX Runtime latency of value + grad at batch 1 (median and p99, one and two threads) and its
throughput at batch 1024, through ``ocr_vn.runtime.ValueFunction`` as the filter calls it, with
torch eager at batch 1 beside it.

Usage: ``python bench/bench_export.py [--model artifacts/export/ocr_vn.onnx] [--checkpoint
artifacts/model/best.ckpt] [--repeats 2000]``; both files come from ``make train``.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

from ocr_vn.checkpoint import load_network
from ocr_vn.runtime import ValueFunction


def describe(microseconds: np.ndarray) -> str:
    return f"median {np.median(microseconds):7.1f} us, p99 {np.percentile(microseconds, 99):7.1f} us"


def latencies(call, repeats: int) -> np.ndarray:
    """Seconds per call, after 50 warm-up calls."""
    for _ in range(50):
        call()
    out = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        call()
        out[i] = time.perf_counter() - start
    return out


def inputs(batch: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    state = np.column_stack([rng.uniform(-0.1, 0.1, (batch, 2)), rng.uniform(-np.pi, np.pi, batch)])
    return (
        state.astype(np.float32),
        rng.uniform(0, 1, (batch, 2)).astype(np.float32),
        rng.uniform(0.2, 10, (batch, 100)).astype(np.float32),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--checkpoint", type=Path, default=Path("artifacts/model/best.ckpt"))
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()

    print(f"machine: {platform.machine()}, Python {platform.python_version()}, model {args.model}")
    single = inputs(1)
    for threads in (1, 2):
        vf = ValueFunction.load(args.model, threads=threads)
        t = latencies(lambda vf=vf: vf(*single), args.repeats) * 1e6
        print(f"  onnxruntime batch 1, {threads} thread(s): {describe(t)}")
    batch = inputs(1024)
    for threads in (1, 2):
        vf = ValueFunction.load(args.model, threads=threads)
        t = latencies(lambda vf=vf: vf(*batch), max(50, args.repeats // 20))
        print(f"  onnxruntime batch 1024, {threads} thread(s): {1024 / np.median(t) / 1e3:8.1f} k queries/s")
    net = load_network(args.checkpoint).net
    tensors = [torch.from_numpy(a) for a in single]
    with torch.no_grad():
        t = latencies(lambda: net.value_and_grad(*tensors), args.repeats) * 1e6
    print(f"  torch eager batch 1 ({torch.get_num_threads()} threads): {describe(t)}")


if __name__ == "__main__":
    main()
