"""Benchmark of training (issue "OCR-VN training").

1. Optimiser steps of a network on one real batch, both gradient methods side by side:
   the explicit chain rule through the sine layers and double-backward autograd; training pairs
   per second and their ratio. Default: the paper model (4 x 512) at the paper batch (50,000).
2. The share of a real Lightning fit's step time spent waiting for data, with the DataModule's
   workers streaming from the grid store.

Usage: ``python bench/bench_train.py [--grids artifacts/grids] [--width 512 --depth 4]
[--states 500] [--steps 3] [--fit-batches 20] [--workers 1]``; the store must exist (``make data``).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import lightning as L
import numpy as np
import torch

from data.datamodule import GridPairDataModule, collate
from data.pairs import PairSampler, PreparedEnvironment
from data.store import GridStore
from ocr_vn.module import OCRVNModule
from ocr_vn.siren import OCRValueNetwork, network_kwargs


class DataWait(L.Callback):
    """Time between one training batch's end and the next one's start: the wait for data."""

    def __init__(self) -> None:
        self.waits: list[float] = []
        self.steps: list[float] = []
        self._end: float | None = None
        self._start = 0.0

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        now = time.perf_counter()
        if self._end is not None:
            self.waits.append(now - self._end)
        self._start = now

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._end = time.perf_counter()
        self.steps.append(self._end - self._start)


def step_time(module: OCRVNModule, batch: dict[str, torch.Tensor], steps: int) -> float:
    """Median seconds of one optimiser step (loss, backward, update), after a warm-up step."""
    optimizer = module.configure_optimizers()
    times = []
    for _ in range(steps + 1):
        start = time.perf_counter()
        optimizer.zero_grad()
        value, grad = module.value_and_grad(batch)
        loss = (value - batch["value"]).pow(2).mean() + (grad - batch["grad"]).pow(2).sum(-1).mean()
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return float(np.median(times[1:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grids", type=Path, default=Path("artifacts/grids"))
    parser.add_argument("--width", type=int, default=512)
    parser.add_argument("--depth", type=int, default=4)
    parser.add_argument("--environments", type=int, default=10, help="E per batch (E x 10 x S pairs)")
    parser.add_argument("--states", type=int, default=500, help="S per origin (10 x 10 x S pairs)")
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--fit-batches", type=int, default=20)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    datamodule = GridPairDataModule(
        args.grids,
        environments_per_batch=args.environments,
        states_per_origin=args.states,
        num_workers=args.workers,
    )
    datamodule.setup("fit")
    kwargs = network_kwargs(datamodule.deployment_spec)
    store = GridStore(args.grids / "train")
    sampler = PairSampler(store.spec.grid, store.spec.environments.robot_radius, datamodule.sampling)
    rng = np.random.default_rng(0)
    batch = collate(
        [
            sampler.sample(PreparedEnvironment.from_grid(store.load(i), store.spec.grid), rng)
            for i in range(args.environments)
        ]
    )
    pairs = len(batch["value"])
    print(f"machine: {platform.machine()}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"network {args.depth} x {args.width}, batch {pairs} pairs")
    seconds = {}
    for method in ("explicit", "autograd"):
        torch.manual_seed(0)
        net = OCRValueNetwork(width=args.width, depth=args.depth, **kwargs)
        module = OCRVNModule(
            net, optimizer=lambda params: torch.optim.Adam(params, lr=1e-5), grad_method=method
        )
        seconds[method] = step_time(module, batch, args.steps)
        print(
            f"  {method:9} {seconds[method] * 1e3:8.0f} ms/step  "
            f"{pairs / seconds[method] / 1e3:8.1f} k pairs/s"
        )
    print(f"  autograd / explicit step time: {seconds['autograd'] / seconds['explicit']:.2f}")

    wait = DataWait()
    torch.manual_seed(0)
    net = OCRValueNetwork(width=args.width, depth=args.depth, **kwargs)
    module = OCRVNModule(net, optimizer=lambda params: torch.optim.Adam(params, lr=1e-5))
    trainer = L.Trainer(
        max_steps=args.fit_batches,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[wait],
    )
    datamodule.train_batches_per_epoch = args.fit_batches * max(args.workers, 1)
    trainer.fit(module, datamodule)
    waits, steps = np.array(wait.waits), np.array(wait.steps[1:])
    share = waits.sum() / (waits.sum() + steps.sum())
    print(
        f"  fit with {args.workers} worker(s): {np.median(steps) * 1e3:.0f} ms/step median, waiting for data "
        f"{np.median(waits) * 1e3:.1f} ms median, {share:.1%} of step time"
    )


if __name__ == "__main__":
    main()
