"""``python train.py``: fit the OCR value network on the grid store (docs/data.md, docs/training.md).

``train(cfg)`` composes the datamodule, the network, the LightningModule, the callbacks, the
logger and the trainer from the config, fits, and copies the best checkpoint to
``${paths.model}/best.ckpt``; ``main`` is the Hydra entry point around it. Each job of a multirun
also calibrates and exports, all into its own ``<artifacts>/runs/<overrides>`` (``ocr_vn.sweep``).
"""

from __future__ import annotations

import logging
import shutil
import time
import warnings
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import WandbLogger
from omegaconf import DictConfig, OmegaConf

from ocr_vn.siren import network_kwargs
from ocr_vn.sweep import job_folder, overridden, override_key, run_summary, write_run_summary
from ocr_vn.utils import atomic_write, atomic_write_text

log = logging.getLogger(__name__)
REPORTED = ("loss", "value_mae", "grad_mae", "unsafe_predicted_safe", "safe_predicted_unsafe")


def _validation_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    return {name: float(metrics[f"val/{name}"]) for name in REPORTED if f"val/{name}" in metrics}


class _DropLitLoggerTip(logging.Filter):
    """Drops Lightning's advertisement for its LitLogger service, which it logs on every fit."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("💡 Tip")


_LITLOGGER_TIP = _DropLitLoggerTip()


def quiet_dependencies() -> None:
    """Silences what dependencies print during a fit that a user of ``train.py`` cannot act on.

    Each filter matches one message by its text and the module that emits it, so any other
    warning of the same packages still shows.
    """
    # Lightning's _tree_flatten builds torch.utils._pytree.LeafSpec(), which torch deprecates in
    # favour of TreeSpec.is_leaf(); Lightning calls it, not we
    warnings.filterwarnings(
        "ignore", r"`isinstance\(treespec, LeafSpec\)` is deprecated", FutureWarning,
        r"lightning\.pytorch\.utilities\._pytree",
    )  # fmt: skip
    # Lightning warns of every IterableDataset with a __len__ that, with several workers, the
    # length may be wrong unless each worker draws its own data. PairStream's workers take disjoint
    # shares of the environments and its __len__ counts exactly what they yield
    # (data.datamodule.PairStream; tests/test_datamodule.py checks it), and Lightning needs that
    # length for the progress bar and for the cosine schedule's total steps.
    warnings.filterwarnings(
        "ignore", r"Your `IterableDataset` has `__len__` defined", UserWarning,
        r"lightning\.pytorch\.utilities\.data",
    )  # fmt: skip
    # Lightning's checkpointing imports gcsfs, where installed, to ask whether a path is object
    # storage; gcsfs logs at INFO on import that its experimental features are on
    logging.getLogger("gcsfs").setLevel(logging.WARNING)
    logging.getLogger("lightning.pytorch.utilities.rank_zero").addFilter(_LITLOGGER_TIP)


def _without_anonymous(logger: Any) -> Any:
    """The logger, for a ``WandbLogger`` without the ``anonymous`` argument to ``wandb.init``.

    Lightning's WandbLogger passes ``anonymous`` to ``wandb.init`` always (None unless asked), and
    wandb, which dropped anonymous mode, prints a warning whenever the argument is given: not
    passing it changes nothing else.
    """
    if isinstance(logger, WandbLogger) and isinstance(getattr(logger, "_wandb_init", None), dict):
        if logger._wandb_init.get("anonymous") is None:
            logger._wandb_init.pop("anonymous", None)
    return logger


def train(cfg: DictConfig) -> tuple[dict[str, float], dict[str, Any]]:
    """Trains as configured; returns (validation metrics, the objects that did it).

    The returned metrics are those of the last validation; ``objects["untrained"]`` holds the
    untrained network's, when ``validate_untrained`` is set.
    """
    L.seed_everything(cfg.seed, workers=True)
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")  # fails here, before any training, on a bad store or batch setting
    spec = datamodule.deployment_spec
    net = instantiate(cfg.model.net, **network_kwargs(spec))
    model = instantiate(cfg.model, net=net, spec=spec.to_dict())
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    logger = _without_anonymous(instantiate(cfg.logger)) if cfg.get("logger") else False
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=logger)
    if logger:
        logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    objects: dict[str, Any] = {"datamodule": datamodule, "model": model, "trainer": trainer}
    if cfg.get("validate_untrained") and cfg.get("ckpt_path") is None:
        objects["untrained"] = _validation_metrics(trainer.validate(model, datamodule, verbose=False)[0])
    # a resumed checkpoint is data we may not have written this run: no unpickling
    trainer.fit(model, datamodule, ckpt_path=cfg.get("ckpt_path"), weights_only=True)
    metrics = _validation_metrics(trainer.callback_metrics)

    checkpoint = next((c for c in callbacks if isinstance(c, ModelCheckpoint)), None)
    if trainer.is_global_zero and checkpoint is not None and checkpoint.best_model_path:
        best = Path(cfg.paths.model) / "best.ckpt"
        atomic_write(best, lambda tmp: shutil.copyfile(checkpoint.best_model_path, tmp))
        # the resolved config beside the model: export records its checksum
        resolved = OmegaConf.to_yaml(cfg, resolve=True)
        atomic_write_text(Path(cfg.paths.output_dir) / "train_config.yaml", resolved)
        atomic_write_text(best.with_name("train_config.yaml"), resolved)
        objects["best_checkpoint"] = best
        objects["best_loss"] = float(checkpoint.best_model_score)
        if "untrained" in objects:
            for name, trained in metrics.items():
                log.info(
                    "val/%-22s untrained %9.4f -> trained %9.4f", name, objects["untrained"][name], trained
                )
        log.info("best checkpoint (val/loss %.4f): %s", float(checkpoint.best_model_score), best)
        log.info("run directory: %s", cfg.paths.output_dir)
    return metrics, objects


def sweep_job(cfg: DictConfig) -> dict[str, float]:
    """One job of a multirun: train, calibrate and export into the job's own folder, and leave its
    ``run.json`` for the sweep's table (``ocr_vn.sweep.SweepTable``)."""
    from calibration.__main__ import calibrate
    from export.__main__ import export

    hydra_cfg = HydraConfig.get()
    if not overridden(list(hydra_cfg.overrides.task), "paths.trained"):
        cfg.paths.trained = str(job_folder(cfg.paths.artifacts, hydra_cfg.job.override_dirname))
    log.info("job %s: model, calibration and export under %s", hydra_cfg.job.num, cfg.paths.trained)
    start = time.perf_counter()
    metrics, objects = train(cfg)
    if not objects["trainer"].is_global_zero:  # under DDP, one process calibrates and exports
        return metrics
    calibration = calibrate(cfg)
    export(cfg)
    excluded = set(hydra_cfg.job.config.override_dirname.exclude_keys)
    overrides = [o for o in hydra_cfg.overrides.task if override_key(o) not in excluded]
    summary = run_summary(
        int(hydra_cfg.job.num), overrides, Path(cfg.paths.trained), metrics,
        objects.get("best_loss"), calibration, (time.perf_counter() - start) / 60,
    )  # fmt: skip
    write_run_summary(summary, Path(cfg.paths.trained), Path(cfg.paths.output_dir))
    return metrics


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    # float32 matmuls on CPU gain nothing from lower precision; on GPUs TF32 is worth it
    torch.set_float32_matmul_precision("high")
    quiet_dependencies()
    if HydraConfig.get().mode == RunMode.MULTIRUN:
        metrics = sweep_job(cfg)
    else:
        metrics, _ = train(cfg)
    return metrics.get("loss")  # for Hydra sweepers that optimise the validation loss


if __name__ == "__main__":
    main()
