"""Every ``bench/bench_*.py`` runs at a smoke size on the smoke model and store, so that a renamed
class or a changed signature breaks CI rather than a user's ``make bench``. Figures are not checked:
speed is measured by the scripts, never asserted."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.name for p in (ROOT / "bench").glob("bench_*.py"))
# the slowest smoke runs (15-40 s each), under `make test-full`: training, the walking Go1, the
# oracle's grids, the movers and the obstacle-speed estimator have their own tests in `make test`
SLOW = {"bench_train.py", "bench_go1.py", "bench_oracle.py", "bench_movers.py", "bench_obstacle_motion.py"}


def smoke_arguments(artifacts: Path, tmp: Path) -> dict[str, list[str]]:
    """Each script's smallest meaningful run on the smoke artifacts."""
    model = ["--model", str(artifacts / "export" / "ocr_vn.onnx")]
    checkpoint = ["--checkpoint", str(artifacts / "model" / "best.ckpt")]
    grids = ["--grids", str(artifacts / "grids")]
    return {
        "bench_abs.py": [
            "--abs-dir", str(ROOT / "docs" / "results" / "reference" / "abs"), "--decisions", "50",
            "--repeats", "20",
        ],
        "bench_export.py": [*model, *checkpoint, "--repeats", "20"],
        "bench_filter.py": [*model, *checkpoint, "--repeats", "20"],
        "bench_generate.py": ["--presets", "smoke", "--envs", "1", "--rounds", "1"],
        "bench_go1.py": [
            *model, "--timeout", "0.5", "--skip-box", "--script-scale", "0.05",
            "--figure", str(tmp / "go1.png"),
        ],
        "bench_go1_gaits.py": ["--policies", "go1_slow", "--hold", "1.5"],
        "bench_lockstep.py": [
            *model, "--trials", "1", "--timeout", "0.5", "--repeats", "1", "--filters", "none", "ocr", "cbf",
        ],
        "bench_movers.py": [*model, "--trials", "1", "--timeout", "0.5", "--repeats", "1"],
        "bench_nnls.py": ["--stand", "0.1", "--trot", "0.2", "--repeats", "2"],
        "bench_node.py": [*model, "--repeats", "20"],
        "bench_node_replay.py": [
            *model, "--policies", "agile", "--conditions", "easy", "--distances", "1.5", "--timeout", "2.5",
        ],
        "bench_obstacle_motion.py": ["--speeds", "0.6", "--scenes", "1"],
        "bench_oracle.py": ["--scenes", "1", "--difficulties", "easy", "--workers", "1"],
        "bench_pairs.py": [
            *grids, "--batches", "2", "--environments", "2", "--origins", "2", "--states", "10",
        ],
        "bench_sim.py": [*model, "--timeout", "0.5"],
        "bench_train.py": [
            *grids, "--width", "16", "--depth", "1", "--environments", "2", "--states", "10", "--steps", "2",
            "--train-steps", "2", "--fit-batches", "2",
        ],
    }  # fmt: skip


def test_every_bench_script_has_a_smoke_run(tmp_path: Path) -> None:
    assert SCRIPTS and set(SCRIPTS) == set(smoke_arguments(tmp_path, tmp_path)), (
        "add the new script's smoke run"
    )


@pytest.mark.parametrize(
    "script", [pytest.param(s, marks=pytest.mark.slow) if s in SLOW else s for s in SCRIPTS]
)
def test_the_bench_script_runs_at_a_smoke_size(script: str, exported_smoke: Path, tmp_path: Path) -> None:
    arguments = smoke_arguments(exported_smoke, tmp_path)[script]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *arguments],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, (
        f"{script} {' '.join(arguments)}:\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    )
    assert "machine:" in done.stdout  # every script names the machine its figures come from
