"""Timing helpers shared by the benchmarks (imported as ``timing`` when a script runs from bench/)."""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def timed(call: Callable[[], object], repeats: int, warmup: int = 20) -> np.ndarray:
    """Seconds per call (repeats,), after ``warmup`` untimed calls."""
    for _ in range(warmup):
        call()
    out = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        call()
        out[i] = time.perf_counter() - start
    return out


def latency(seconds: np.ndarray) -> str:
    """'median ... us, p99 ... us'."""
    return f"median {np.median(seconds) * 1e6:8.1f} us, p99 {np.percentile(seconds, 99) * 1e6:8.1f} us"


def model_arguments(description: str) -> argparse.Namespace:
    """--model (the ONNX file), --checkpoint and --repeats, as ``make train`` lays them out."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--checkpoint", type=Path, default=Path("artifacts/model/best.ckpt"))
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, model {args.model}")
    return args
