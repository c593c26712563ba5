"""The LightningModule that trains the OCR value network (docs/training.md).

Loss = mean w (V_psi - V)^2 + grad_weight * mean w ||dV_psi/dx_r - dV/dx_r||^2 over the batch,
with w = 1 + boundary_weight * exp(-(V / boundary_width)^2) normalised to mean 1: the filter
decides near V = 0, so errors there cost more (boundary_weight = 0 is the paper's plain mean).
With overestimate_weight > 0 the value term of a pair that V_psi rates too high weighs
(1 + overestimate_weight) times more: the calibration's level (eq. 13) is set by how high the
network rates unsafe states, and an under-estimate only costs liveness.
Validation supervises the gradient too; the explicit chain rule needs no autograd, and the
autograd method runs under ``torch.enable_grad()`` (the trainer must not use inference mode).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from typing import Any

import lightning as L
import torch

from ocr_vn.siren import ADDED_CONFIG_DEFAULTS, OCRValueNetwork
from ocr_vn.spec import DeploymentSpec
from ocr_vn.utils import check_integer

log = logging.getLogger(__name__)

GRAD_METHODS = ("explicit", "autograd")
PRECISIONS = ("32", "bf16", "auto")
SCHEDULERS = ("constant", "cosine")
Batch = dict[str, torch.Tensor]


class OCRVNModule(L.LightningModule):
    """Trains ``net`` on (x_r, dbar, scan) -> (V, grad V) pairs.

    Args:
        net: the value network (saved in checkpoints through its ``config``).
        optimizer: a partial that takes the parameters (``_partial_: true`` in the config).
        grad_weight: weight of the gradient term (paper 1).
        grad_method: "explicit" (chain rule through the sine layers) or "autograd" (double backward).
        precision: "32" (float32 throughout), "bf16" (the hidden layers under bfloat16 autocast;
            the first layer, the clearance prior and the loss stay float32: ocr_vn/siren.py) or
            "auto" (bf16 where the device has bf16 arithmetic units, else "32"; resolved when the
            fit starts, see ``native_bf16``). Validation always scores the network as it is
            deployed, in float32.
        compile: run the training and validation passes through ``torch.compile`` (the
            explicit gradient only: double backward does not compile).
        boundary_weight: extra weight of pairs near V = 0 (0: the paper's unweighted loss).
        boundary_width: m, the width of that weight.
        overestimate_weight: extra weight of the value error where V_psi > V (0: symmetric).
        scheduler: "constant" (paper) or "cosine" (linear warm-up, then cosine decay to zero over
            the run's optimiser steps).
        warmup_steps: steps of the cosine schedule's linear warm-up.
        spec: the deployment contract of the data it trains on (``DeploymentSpec.to_dict()`` form,
            which survives ``hydra.utils.instantiate``); saved in every checkpoint.
    """

    def __init__(
        self,
        net: OCRValueNetwork,
        optimizer: Callable[..., torch.optim.Optimizer],
        grad_weight: float = 1.0,
        grad_method: str = "explicit",
        precision: str = "32",
        compile: bool = False,
        boundary_weight: float = 0.0,
        boundary_width: float = 0.3,
        overestimate_weight: float = 0.0,
        scheduler: str = "constant",
        warmup_steps: int = 0,
        spec: Mapping[str, Any] | None = None,
    ):
        super().__init__()
        if grad_method not in GRAD_METHODS:
            raise ValueError(f"model.grad_method must be one of {GRAD_METHODS}, got {grad_method!r}")
        if precision not in PRECISIONS:
            raise ValueError(f"model.precision must be one of {PRECISIONS}, got {precision!r}")
        if compile and grad_method != "explicit":
            raise ValueError(
                "model.compile=true needs model.grad_method=explicit (double backward does not compile)"
            )
        if not grad_weight >= 0:
            raise ValueError(f"model.grad_weight must be >= 0, got {grad_weight}")
        if not (boundary_weight >= 0 and boundary_width > 0):
            raise ValueError(
                f"model.boundary_weight must be >= 0 and model.boundary_width > 0 m, got "
                f"{boundary_weight} and {boundary_width}"
            )
        if not overestimate_weight >= 0:
            raise ValueError(f"model.overestimate_weight must be >= 0, got {overestimate_weight}")
        if scheduler not in SCHEDULERS:
            raise ValueError(f"model.scheduler must be one of {SCHEDULERS}, got {scheduler!r}")
        check_integer("model.warmup_steps", warmup_steps, least=0)
        # the optimizer partial is config, not data: checkpoints stay loadable with weights_only=True
        self.save_hyperparameters(ignore=["net", "optimizer", "spec"])
        self.net = net
        self.optimizer_factory = optimizer
        self.grad_weight = grad_weight
        self.grad_method = grad_method
        self.precision = precision
        eager = self._eager_value_and_grad
        self._value_and_grad = torch.compile(eager) if compile else eager
        self.boundary_weight, self.boundary_width = boundary_weight, boundary_width
        self.overestimate_weight = overestimate_weight
        self.scheduler, self.warmup_steps = scheduler, warmup_steps
        self.spec = None if spec is None else DeploymentSpec.from_dict(spec, "model.spec")

    def value_and_grad(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """V (B,) and dV/dx_r (B, 3), float32, by the configured method, precision and compiler."""
        return self._value_and_grad(batch["state"], batch["disturbance_bound"], batch["lidar"], self.training)

    def _eager_value_and_grad(
        self, state: torch.Tensor, disturbance_bound: torch.Tensor, lidar: torch.Tensor, training: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        inputs = (state, disturbance_bound, lidar)
        low_precision = training and self.precision == "bf16"
        with torch.autocast(state.device.type, dtype=torch.bfloat16, enabled=low_precision):
            if self.grad_method == "explicit":
                return self.net.value_and_grad(*inputs)
            return self.net.value_and_grad_autograd(*inputs, create_graph=training)

    def _shared_step(self, batch: Batch, stage: str) -> torch.Tensor:
        value, grad = self.value_and_grad(batch)
        value_error = value - batch["value"]
        grad_error = grad - batch["grad"]
        value_mse = value_error.pow(2).mean()
        grad_mse = grad_error.pow(2).sum(-1).mean()
        loss = self._loss(batch["value"], value_error, grad_error)
        unsafe = batch["value"] <= 0
        predicted_safe = value.detach() > 0
        metrics = {
            f"{stage}/value_mse": value_mse.detach(),
            f"{stage}/grad_mse": grad_mse.detach(),
            f"{stage}/value_mae": value_error.detach().abs().mean(),
            f"{stage}/grad_mae": grad_error.detach().abs().mean(),
            # rates among the truly unsafe and the truly safe states of the batch
            f"{stage}/unsafe_predicted_safe": _rate(predicted_safe, unsafe),
            f"{stage}/safe_predicted_unsafe": _rate(~predicted_safe, ~unsafe),
        }
        self.log_dict(metrics, prog_bar=False, batch_size=len(value), sync_dist=stage != "train")
        self.log(
            f"{stage}/loss", loss.detach(), prog_bar=True, batch_size=len(value), sync_dist=stage != "train"
        )
        return loss

    def _loss(
        self, target: torch.Tensor, value_error: torch.Tensor, grad_error: torch.Tensor
    ) -> torch.Tensor:
        """The weighted loss of the module docstring; target V (B,) m, errors of V (B,) and grad V (B, 3)."""
        weight = torch.ones_like(target)
        if self.boundary_weight > 0:
            weight = 1 + self.boundary_weight * torch.exp(-((target / self.boundary_width) ** 2))
            weight = weight / weight.mean()
        value_weight = weight
        if self.overestimate_weight > 0:
            value_weight = weight * (1 + self.overestimate_weight * (value_error.detach() > 0))
        grad_term = self.grad_weight * weight * grad_error.pow(2).sum(-1)
        return (value_weight * value_error.pow(2) + grad_term).mean()

    def training_step(self, batch: Batch, batch_idx: int) -> torch.Tensor:
        loss = self._shared_step(batch, "train")
        if not torch.isfinite(loss):
            finite = {k: bool(torch.isfinite(v).all()) for k, v in batch.items()}
            raise FloatingPointError(
                f"non-finite training loss {loss.item()} at epoch {self.current_epoch}, batch {batch_idx} "
                f"(global step {self.global_step}); inputs finite: {finite}"
            )
        return loss

    def on_fit_start(self) -> None:
        if self.precision == "auto":
            self.precision = "bf16" if native_bf16(self.device) else "32"
            self.hparams["precision"] = self.precision  # checkpoints record what ran
            log.info("model.precision=auto: training in %s on this %s", self.precision, self.device.type)

    def setup(self, stage: str) -> None:
        # Lightning validates inside fit without inference mode, but trainer.validate and
        # trainer.test honour trainer.inference_mode, which enable_grad cannot lift
        loop = {"validate": self.trainer.validate_loop, "test": self.trainer.test_loop}.get(stage)
        if self.grad_method == "autograd" and loop is not None and loop.inference_mode:
            raise ValueError(
                "model.grad_method=autograd needs autograd in validation: set trainer.inference_mode=false"
            )

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        self._shared_step(batch, "val")

    def test_step(self, batch: Batch, batch_idx: int) -> None:
        self._shared_step(batch, "test")

    def configure_optimizers(self) -> torch.optim.Optimizer | dict[str, Any]:
        optimizer = self.optimizer_factory(params=self.parameters())
        if self.scheduler == "constant":
            return optimizer
        total = max(int(self.trainer.estimated_stepping_batches), self.warmup_steps + 1)
        warmup = self.warmup_steps

        def factor(step: int) -> float:
            if step < warmup:
                return (step + 1) / warmup
            return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / (total - warmup))))

        schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["net_config"] = dict(self.net.config)
        if self.spec is not None:
            checkpoint["deployment_spec"] = self.spec.to_dict()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        stored = checkpoint.get("net_config")
        if stored is None:
            raise ValueError("the checkpoint has no net_config: it was not written by OCRVNModule")
        stored = {**ADDED_CONFIG_DEFAULTS, **stored}
        differences = {k: (stored.get(k), v) for k, v in self.net.config.items() if stored.get(k) != v}
        if differences:
            detail = ", ".join(
                f"{k}: checkpoint {a!r}, this model {b!r}" for k, (a, b) in differences.items()
            )
            raise ValueError(f"the checkpoint is for a different network or input spec: {detail}")
        if self.spec is not None:
            resumed = DeploymentSpec.from_dict(checkpoint.get("deployment_spec"), "the resumed checkpoint")
            resumed.require_match(self.spec, "the resumed checkpoint", "this run's data")


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes in bfloat16 natively: a CUDA GPU that supports it, or a CPU with
    AMX-BF16 or AVX512-BF16 units. Elsewhere autocast emulates bf16, on an AVX2 CPU about 18x
    slower than float32 (bench/bench_train.py).
    """
    if device.type == "cuda":  # compute capability 8 (Ampere) and later; earlier GPUs emulate it
        return torch.cuda.is_available() and torch.cuda.get_device_capability(device)[0] >= 8
    if device.type == "cpu":
        capabilities = torch.cpu.get_capabilities()
        return bool(capabilities.get("amx_bf16") or capabilities.get("avx512_bf16"))
    return False


def _rate(event: torch.Tensor, among: torch.Tensor) -> torch.Tensor:
    """Fraction of ``among`` where ``event`` holds (0 when ``among`` is empty)."""
    count = among.sum()
    return (event & among).sum() / count.clamp(min=1)
