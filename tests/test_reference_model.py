"""The committed reference model: the file the rendered results name, and `make sim`'s model when
no trained one exists."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from ocr_vn.runtime import ValueFunction
from ocr_vn.utils import file_sha256
from sim.benchmark.runner import REFERENCE_MODEL

REPO = Path(__file__).resolve().parents[1]
# `make test` runs the tests: a make inside it would print as a sub-make and inherit its flags
OUTSIDE_MAKE = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
REFERENCE = REPO / "docs" / "results" / "reference"


def test_the_checksums_hold() -> None:
    lines = (REFERENCE / "SHA256SUMS").read_text().splitlines()
    assert len(lines) == 3
    for line in lines:
        digest, name = line.split()
        assert file_sha256(REFERENCE / name) == digest, name


@pytest.mark.parametrize("results", ["disc", "go1", "calibration"])
def test_the_rendered_results_come_from_the_reference_model(results: str) -> None:
    provenance = json.loads((REPO / "docs" / "results" / results / "provenance.json").read_text())
    assert provenance["model"]["sha256"] == file_sha256(REPO / REFERENCE_MODEL)


def test_its_metadata_names_its_training_configuration_and_its_calibration() -> None:
    model = ValueFunction.load(REPO / REFERENCE_MODEL)
    calibration = json.loads((REFERENCE / "calibration" / "calibration.json").read_text())
    assert model.metadata["train_config_sha256"] == file_sha256(REFERENCE / "train_config.yaml")
    assert model.metadata["checkpoint_sha256"] == calibration["model_sha256"]
    assert model.delta == pytest.approx(calibration["deployed"]["delta"], abs=1e-12)


def _make_sim(artifacts: Path) -> str:
    """The command `make sim` would run with ``ARTIFACTS=artifacts`` (make -n, the venv taken as built)."""
    result = subprocess.run(
        ["make", "-n", "--no-print-directory", "-o", ".venv/.installed", "sim", f"ARTIFACTS={artifacts}"],
        cwd=REPO, capture_output=True, text=True, check=True, env=OUTSIDE_MAKE,
    )  # fmt: skip
    return result.stdout


def test_make_sim_benchmarks_the_reference_model_only_without_a_trained_one(tmp_path: Path) -> None:
    without = _make_sim(tmp_path)
    assert f"benchmark.onnx={REFERENCE_MODEL}" in without and "no trained model" in without
    assert f"benchmark.output_dir={tmp_path}/sim_reference" in without
    trained = tmp_path / "export" / "ocr_vn.onnx"
    trained.parent.mkdir()
    trained.write_bytes(b"")
    with_model = _make_sim(tmp_path)
    assert f"benchmark.onnx={trained}" in with_model and "no trained model" not in with_model
    assert f"benchmark.output_dir={tmp_path}/sim\n" in with_model


def test_the_reference_abs_baseline_is_the_one_the_abs_results_ran() -> None:
    folder = REFERENCE / "abs"
    for line in (folder / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split()
        assert file_sha256(folder / name) == digest, name
    for results in ("abs/disc", "abs/grid"):
        settings = json.loads((REPO / "docs" / "results" / results / "settings.json").read_text())
        assert settings["abs_sha256"] == {
            name: file_sha256(folder / name) for name in ("agile.onnx", "reach_avoid.onnx")
        }
    # the trainer's settings beside the networks are the training's results
    trained = json.loads((REPO / "docs" / "results" / "abs" / "train" / "settings.json").read_text())
    assert json.loads((folder / "settings.json").read_text()) == trained
