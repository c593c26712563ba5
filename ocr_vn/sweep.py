"""Training sweeps that keep every model (docs/training.md#sweeps).

Each job of ``python train.py -m ...`` trains, calibrates and exports into its own folder,
``<artifacts>/runs/<its overrides>`` (``seed-1``, ``model.optimizer.lr-0.0001+seed-0``), beside the
shared grid store, and leaves a ``run.json`` there and in its Hydra job directory. When the
launcher has seen every job end, ``SweepTable`` writes one table of the jobs into the sweep
directory (``sweep.md``, ``sweep.csv``) and logs it.
"""

from __future__ import annotations

import csv
import io
import json
import logging
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from ocr_vn.utils import atomic_write_text

log = logging.getLogger(__name__)
RUNS = "runs"
SUMMARY = "run.json"
COLUMNS = ("job", "overrides", "val_loss", "delta", "near_boundary_mae", "minutes", "folder")


def job_folder(artifacts: str | Path, override_dirname: str) -> Path:
    """``<artifacts>/runs/<override_dirname>``: where one job of a training sweep keeps its model,
    calibration and export (``default`` for a job without overrides)."""
    return Path(artifacts) / RUNS / (override_dirname or "default")


def override_key(override: str) -> str:
    """The key an override sets: ``paths.trained`` of ``paths.trained=x``, ``+paths.trained=x``,
    ``++paths.trained=x`` and ``~paths.trained``."""
    return override.split("=", 1)[0].lstrip("+~")


def overridden(task_overrides: list[str], key: str) -> bool:
    """Whether the command line sets ``key``."""
    return any(override_key(o) == key for o in task_overrides)


def run_summary(
    job: int, overrides: list[str], folder: Path, metrics: dict[str, float], best_loss: float | None,
    calibration: dict[str, Any], minutes: float,
) -> dict[str, Any]:  # fmt: skip
    """One job's row: its overrides (those that name its folder), the best val/loss (the model
    kept), the deployed delta (m), the near-boundary MAE (m) and the wall time of train, calibrate
    and export (min)."""
    return {
        "job": job,
        "overrides": overrides,
        "folder": str(folder),
        "val_loss": best_loss,
        "last_validation": metrics,
        "delta": calibration["deployed"]["delta"],
        "near_boundary_mae": calibration["near_boundary_mae"],
        "minutes": round(minutes, 2),
    }


def write_run_summary(summary: dict[str, Any], *folders: Path) -> None:
    """``run.json`` into each folder (the job's model folder and its Hydra job directory)."""
    text = json.dumps(summary, indent=2)
    for folder in folders:
        atomic_write_text(Path(folder) / SUMMARY, text)


def _cell(value: Any, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    if isinstance(value, list):
        return " ".join(value) or "(none)"
    return str(value)


def sweep_table(summaries: list[dict[str, Any]]) -> str:
    """The jobs as one markdown table, by job number."""
    lines = [
        "| job | overrides | val/loss | delta (m) | near-boundary MAE (m) | minutes | folder |",
        "| ---: | --- | ---: | ---: | ---: | ---: | --- |",
    ]
    for s in sorted(summaries, key=lambda s: s["job"]):
        lines.append("| " + " | ".join(_cell(s[c], 2 if c == "minutes" else 4) for c in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def _csv(summaries: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for s in sorted(summaries, key=lambda s: s["job"]):
        writer.writerow({**s, "overrides": " ".join(s["overrides"])})
    return buffer.getvalue()


def collect(sweep_dir: Path) -> list[dict[str, Any]]:
    """The ``run.json`` of every job directory under ``sweep_dir``."""
    return [json.loads(p.read_text()) for p in sorted(Path(sweep_dir).glob(f"*/{SUMMARY}"))]


class SweepTable(Callback):
    """After a training multirun: ``sweep.md`` and ``sweep.csv`` in the sweep directory, one row per
    job that finished (a failed job has no ``run.json`` and is named as missing)."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        summaries = collect(sweep_dir)
        jobs = sorted(p.name for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit())
        missing = sorted(set(jobs) - {str(s["job"]) for s in summaries}, key=int)
        if missing:
            log.warning("jobs %s of %s wrote no %s: they failed before export", missing, sweep_dir, SUMMARY)
        if not summaries:
            return
        table = sweep_table(summaries)
        atomic_write_text(sweep_dir / "sweep.md", table)
        atomic_write_text(sweep_dir / "sweep.csv", _csv(summaries))
        log.info("the sweep's %d jobs (%s):\n%s", len(summaries), sweep_dir / "sweep.md", table)
