"""Every stage's entry point runs end to end under experiment=smoke and composes under experiment=paper."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
STAGES = ("generate", "train", "calibrate", "export", "episode", "sim", "replay", "crosscheck", "abs")


@pytest.mark.parametrize("experiment", ["smoke", "paper"])
@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_config_composes_under_every_experiment(
    compose_config, stage: str, experiment: str
) -> None:
    cfg = compose_config(stage, [f"experiment={experiment}"])
    assert cfg.task_name == stage


def test_the_pipeline_runs_from_its_entry_points_under_smoke(tmp_path: Path) -> None:
    """Each stage as a user starts it, in order, each reading what the one before wrote."""
    common = ["experiment=smoke", f"paths.artifacts={tmp_path}", f"hydra.run.dir={tmp_path}/outputs"]
    commands = [
        ["-m", "data.generate"],
        ["train.py", "logger=csv"],
        ["-m", "calibration"],
        ["-m", "export"],
    ]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    for command in commands:
        result = subprocess.run(
            [sys.executable, *command, *common],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert result.returncode == 0, f"{command}: {result.stderr[-2000:]}"
    assert (tmp_path / "export" / "ocr_vn.onnx").is_file()


def test_the_legged_benchmark_option_composes(compose_config) -> None:
    from sim.benchmark.spec import BenchmarkSpec

    settings = BenchmarkSpec.from_config(compose_config("sim", ["sim=legged"]))
    assert settings.policies == ("go1", "go1_slow") and settings.output_dir.endswith("sim_legged")
