"""Benchmark of training the OCR value network: step speed, accuracy, and time waiting for data.

1. Optimiser steps of a network on one real batch, every way of computing it side by side: the
   explicit chain rule through the sine layers or double-backward autograd, float32 or bf16
   autocast of the hidden layers (``model.precision``), eager or ``torch.compile``
   (``model.compile``); training pairs per second, and the accuracy each reaches: the same
   initial weights trained ``--train-steps`` steps on the same batches, then scored in float32 on
   the same validation pairs (value and gradient MAE, value MAE near the boundary) and the first
   step's deviation from float32 on those pairs. Default: the ``make train`` model (3 x 256) at
   its batch (10,000 pairs).
2. The share of a real Lightning fit's step time spent waiting for data, with the DataModule's
   workers streaming from the grid store.

Usage: ``python bench/bench_train.py [--grids artifacts/grids] [--width 256 --depth 3]
[--states 100] [--steps 5] [--train-steps 300] [--fit-batches 20] [--workers 1]``; the store must
exist (``make data``). The paper's model and batch: ``--width 512 --depth 4 --states 500``.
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
from ocr_vn.module import OCRVNModule, native_bf16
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


Batch = dict[str, torch.Tensor]
# (grad_method, precision, compile): every combination that runs (double backward does not compile)
VARIANTS = [
    ("explicit", "32", False),
    ("explicit", "bf16", False),
    ("explicit", "32", True),
    ("explicit", "bf16", True),
    ("autograd", "32", False),
    ("autograd", "bf16", False),
]
WARMUP_STEPS = 2  # the compiler traces on the first call


def optimizer_step(module: OCRVNModule, optimizer: torch.optim.Optimizer, batch: Batch) -> None:
    optimizer.zero_grad()
    value, grad = module.value_and_grad(batch)
    loss = (value - batch["value"]).pow(2).mean() + (grad - batch["grad"]).pow(2).sum(-1).mean()
    loss.backward()
    optimizer.step()


def step_time(module: OCRVNModule, batch: Batch, steps: int) -> float:
    """Median seconds of one optimiser step (loss, backward, update), after warm-up steps."""
    optimizer = module.configure_optimizers()
    times = []
    for _ in range(steps + WARMUP_STEPS):
        start = time.perf_counter()
        optimizer_step(module, optimizer, batch)
        times.append(time.perf_counter() - start)
    return float(np.median(times[WARMUP_STEPS:]))


def scores(net: OCRValueNetwork, pairs: Batch) -> dict[str, float]:
    """float32 value MAE, gradient MAE and value MAE near the boundary (-0.3 < V < 0.5 m), in m."""
    with torch.no_grad():
        value, grad = net.value_and_grad(pairs["state"], pairs["disturbance_bound"], pairs["lidar"])
    error = (value - pairs["value"]).abs()
    near = (pairs["value"] > -0.3) & (pairs["value"] < 0.5)
    return {
        "value": float(error.mean()),
        "grad": float((grad - pairs["grad"]).abs().mean()),
        "near": float(error[near].mean()),
    }


def sample_batch(store: GridStore, sampler: PairSampler, environments: int, rng) -> Batch:
    indices = rng.choice(len(store), size=environments, replace=len(store) < environments)
    environments = [PreparedEnvironment.from_grid(store.load(int(i)), store.spec.grid) for i in indices]
    return collate([sampler.sample(environment, rng) for environment in environments])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grids", type=Path, default=Path("artifacts/grids"))
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--depth", type=int, default=3)
    parser.add_argument("--environments", type=int, default=10, help="E per batch (E x 10 x S pairs)")
    parser.add_argument("--states", type=int, default=100, help="S per origin (10 x 10 x S pairs)")
    parser.add_argument("--steps", type=int, default=5, help="timed steps per variant")
    parser.add_argument("--train-steps", type=int, default=300, help="steps before the accuracy check")
    parser.add_argument("--lr", type=float, default=2e-4)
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
    batches = [sample_batch(store, sampler, args.environments, rng) for _ in range(max(args.train_steps, 1))]
    validation = sample_batch(GridStore(args.grids / "val"), sampler, args.environments, rng)
    pairs = len(batches[0]["value"])
    print(f"machine: {platform.machine()}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    cpu = torch.cpu.get_capabilities()
    auto = "bf16" if native_bf16(torch.device("cpu")) else "32"
    print(
        f"cpu: {cpu.get('cpu_name')}, capability {torch.backends.cpu.get_cpu_capability()}, "
        f"model.precision=auto -> {auto}"
    )
    print(
        f"network {args.depth} x {args.width}, batch {pairs} pairs; accuracy after {args.train_steps} steps "
        f"at lr {args.lr:g}, on {len(validation['value'])} validation pairs (float32)"
    )
    print(
        f"  {'method':9} {'precision':9} {'compiled':8} {'ms/step':>8} {'k pairs/s':>9} {'speed-up':>8} "
        f"{'first-pass |dV|':>15} {'value MAE':>9} {'grad MAE':>8} {'near MAE':>8}"
    )
    baseline_seconds, reference = None, None
    for method, precision, compiled in VARIANTS:
        torch.manual_seed(0)
        net = OCRValueNetwork(width=args.width, depth=args.depth, **kwargs)
        module = OCRVNModule(
            net,
            optimizer=lambda params: torch.optim.Adam(params, lr=args.lr),
            grad_method=method,
            precision=precision,
            compile=compiled,
        )
        with torch.no_grad():
            first_pass = module.value_and_grad(validation)[0].detach()
        reference = first_pass if reference is None else reference
        deviation = float((first_pass - reference).abs().max())
        optimizer = module.configure_optimizers()
        for batch in batches[: args.train_steps]:
            optimizer_step(module, optimizer, batch)
        accuracy = scores(net, validation)
        seconds = step_time(module, batches[0], args.steps)
        baseline_seconds = baseline_seconds or seconds
        print(
            f"  {method:9} {precision:9} {'yes' if compiled else 'no':8} {seconds * 1e3:8.0f} "
            f"{pairs / seconds / 1e3:9.1f} {baseline_seconds / seconds:7.2f}x {deviation:13.2e} m "
            f"{accuracy['value']:9.4f} {accuracy['grad']:8.4f} {accuracy['near']:8.4f}"
        )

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
