"""ocr_vn.sweep: each job of a training sweep in its own folder, and the sweep's table of jobs."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from ocr_vn.sweep import SweepTable, job_folder, overridden, run_summary, sweep_table, write_run_summary

REPO = Path(__file__).resolve().parents[1]
# `make test` runs the tests: a make inside it would print as a sub-make and inherit its flags
OUTSIDE_MAKE = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
CALIBRATION = {"deployed": {"delta": 0.466}, "near_boundary_mae": 0.101}


def test_each_jobs_folder_is_named_by_its_overrides() -> None:
    assert job_folder("art", "seed-1") == Path("art/runs/seed-1")
    assert job_folder("art", "model.net.width-128+seed-0") == Path("art/runs/model.net.width-128+seed-0")
    assert job_folder("art", "") == Path("art/runs/default")
    assert job_folder("art", "seed-1") != job_folder("art", "seed-2")


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (["paths.trained=x"], True),
        (["+paths.trained=x"], True),
        (["++paths.trained=x"], True),
        (["paths.trained_old=x", "seed=1"], False),
        (["paths.artifacts=x"], False),
    ],
)
def test_overridden_reads_the_key_of_each_override(overrides: list[str], expected: bool) -> None:
    assert overridden(overrides, "paths.trained") is expected


def _summary(job: int, folder: Path, loss: float) -> dict:
    return run_summary(job, [f"seed={job}"], folder, {"loss": loss + 0.01}, loss, CALIBRATION, 1.234)


def test_the_table_lists_every_job_in_job_order(tmp_path: Path) -> None:
    table = sweep_table([_summary(1, tmp_path / "b", 0.2), _summary(0, tmp_path / "a", 0.1)])
    rows = table.splitlines()[2:]
    assert len(rows) == 2 and rows[0].startswith("| 0 | seed=0 | 0.1000 | 0.4660 | 0.1010 | 1.23 |")
    assert rows[1].startswith("| 1 | seed=1 | 0.2000 |")


def test_the_callback_writes_the_table_of_the_jobs_that_finished(tmp_path: Path, caplog) -> None:
    sweep = tmp_path / "sweep"
    for job in (0, 1, 2):
        (sweep / str(job)).mkdir(parents=True)
    for job in (0, 2):  # job 1 failed before export
        folder = tmp_path / "runs" / f"seed-{job}"
        folder.mkdir(parents=True)
        write_run_summary(_summary(job, folder, 0.1 * (job + 1)), folder, sweep / str(job))
    SweepTable().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep)}}}))
    table = (sweep / "sweep.md").read_text()
    assert "| 0 | seed=0 |" in table and "| 2 | seed=2 |" in table and "seed=1" not in table
    lines = (sweep / "sweep.csv").read_text().splitlines()
    assert lines[0] == "job,overrides,val_loss,delta,near_boundary_mae,minutes,folder" and len(lines) == 3
    assert "['1']" in caplog.text  # the failed job is named
    stored = json.loads((tmp_path / "runs" / "seed-2" / "run.json").read_text())
    assert stored["val_loss"] == pytest.approx(0.3)


def test_make_seeds_benchmarks_each_seeds_own_model(tmp_path: Path) -> None:
    result = subprocess.run(
        ["make", "-n", "--no-print-directory", "-o", ".venv/.installed", "-o", "data", "seeds", "SEEDS=1,2",
         f"ARTIFACTS={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, check=True, env=OUTSIDE_MAKE,
    )  # fmt: skip
    train, disc, go1, disc_report, go1_report = result.stdout.splitlines()
    assert "train.py -m seed=1,2" in train
    runs = f"paths.trained={tmp_path}/runs/seed-1,{tmp_path}/runs/seed-2"
    assert runs in disc and runs in go1 and "sim=legged" in go1
    assert disc_report.endswith(f"{tmp_path}/runs/seed-1/sim {tmp_path}/runs/seed-2/sim")
    assert go1_report.endswith(f"{tmp_path}/runs/seed-1/sim_legged {tmp_path}/runs/seed-2/sim_legged")
