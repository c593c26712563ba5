"""Benchmark of the exported model: the calibrated value network as ONNX Runtime runs it.

ONNX Runtime latency of value + grad at batch 1 (median and p99, one and two threads) and its
throughput at batch 1024, through ``ocr_vn.runtime.ValueFunction`` as the filter calls it, with
torch eager at batch 1 beside it.

Usage: ``python bench/bench_export.py [--model artifacts/export/ocr_vn.onnx] [--checkpoint
artifacts/model/best.ckpt] [--repeats 2000]``; both files come from ``make train``.
"""

from __future__ import annotations

import numpy as np
import torch
from timing import latency, model_arguments, timed

from ocr_vn.checkpoint import load_network
from ocr_vn.runtime import ValueFunction


def inputs(batch: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    state = np.column_stack([rng.uniform(-0.1, 0.1, (batch, 2)), rng.uniform(-np.pi, np.pi, batch)])
    return (
        state.astype(np.float32),
        rng.uniform(0, 1, (batch, 2)).astype(np.float32),
        rng.uniform(0.2, 10, (batch, 100)).astype(np.float32),
    )


def main() -> None:
    args = model_arguments(__doc__.splitlines()[0])
    single = inputs(1)
    for threads in (1, 2):
        vf = ValueFunction.load(args.model, threads=threads)
        t = timed(lambda vf=vf: vf(*single), args.repeats)
        print(f"  onnxruntime batch 1, {threads} thread(s): {latency(t)}")
    batch = inputs(1024)
    for threads in (1, 2):
        vf = ValueFunction.load(args.model, threads=threads)
        t = timed(lambda vf=vf: vf(*batch), max(50, args.repeats // 20))
        print(f"  onnxruntime batch 1024, {threads} thread(s): {1024 / np.median(t) / 1e3:8.1f} k queries/s")
    net = load_network(args.checkpoint).net
    tensors = [torch.from_numpy(a) for a in single]
    with torch.no_grad():
        t = timed(lambda: net.value_and_grad(*tensors), args.repeats)
    print(f"  torch eager batch 1 ({torch.get_num_threads()} threads): {latency(t)}")


if __name__ == "__main__":
    main()
