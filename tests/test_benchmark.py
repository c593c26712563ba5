"""The MuJoCo benchmark: pairing, aggregation, resumption, and the smoke run end to end."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from calibration.__main__ import calibrate
from export.__main__ import export
from sim.benchmark import aggregate, benchmark, trial_condition, wilson_interval


@pytest.fixture(scope="module")
def exported_smoke(compose_config, smoke_artifacts: Path) -> Path:
    calibrate(compose_config("calibrate", ["experiment=smoke", f"paths.artifacts={smoke_artifacts}"]))
    export(compose_config("export", ["experiment=smoke", f"paths.artifacts={smoke_artifacts}"]))
    return smoke_artifacts


def smoke_benchmark(compose_config, artifacts: Path, out: Path, *overrides: str):
    return compose_config(
        "sim", ["experiment=smoke", f"paths.artifacts={artifacts}", f"benchmark.output_dir={out}", *overrides]
    )


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_smoke_benchmark_writes_every_output_and_pairs_trials(
    compose_config, exported_smoke: Path, tmp_path: Path
) -> None:
    summary = benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path))
    for name in (
        "trials.csv",
        "summary.csv",
        "report.md",
        "rates.png",
        "safety_grid.png",
        "trajectories.png",
    ):
        assert (tmp_path / name).stat().st_size > 0
    rows = read(tmp_path / "trials.csv")
    assert len(rows) == 2 * 3  # scenes x filters
    assert {r["filter"] for r in rows} == {"none", "ocr", "cbf"}
    for trial in ("0", "1"):
        conditions = {(r["payload"], r["friction"]) for r in rows if r["trial"] == trial}
        assert len(conditions) == 1  # every filter saw the same scene
    assert {(s["filter"], s["trials"]) for s in summary} == {("none", 2), ("ocr", 2), ("cbf", 2)}
    assert "| NVE/agile | ocr |" in (tmp_path / "report.md").read_text()


def test_a_resumed_run_adds_nothing_and_recomputes_only_what_is_missing(
    compose_config, exported_smoke: Path, tmp_path: Path
) -> None:
    cfg = smoke_benchmark(compose_config, exported_smoke, tmp_path)
    benchmark(cfg)
    before = (tmp_path / "trials.csv").read_text()
    benchmark(cfg)
    assert (tmp_path / "trials.csv").read_text() == before
    (tmp_path / "trials" / "hard_0001.csv").unlink()
    benchmark(cfg)
    assert (tmp_path / "trials.csv").read_text() == before  # episodes are deterministic
    with pytest.raises(ValueError, match="other settings"):
        benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path, "benchmark.timeout=5.0"))


def test_scenes_are_a_pure_function_of_seed_difficulty_and_index() -> None:
    a, b = trial_condition(0, "hard", 3), trial_condition(0, "hard", 3)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    assert (a.payload, a.friction) == (b.payload, b.friction)
    assert 0.5 <= abs(a.payload) <= 1.0 and (0.5 <= a.friction <= 0.75 or 1.25 <= a.friction <= 1.5)
    easy = trial_condition(0, "easy", 3)
    assert (easy.payload, easy.friction) == (0.0, 1.0)
    assert not np.array_equal(trial_condition(0, "hard", 4).obstacles, a.obstacles)
    with pytest.raises(ValueError, match="difficulty 'extreme' not found"):
        trial_condition(0, "extreme", 0)


def test_aggregation_on_hand_made_rows() -> None:
    def row(outcome: str, v: float, filter_name: str = "ocr") -> dict:
        cell = {"difficulty": "hard", "planner": "PS", "policy": "agile", "filter": filter_name}
        return {**cell, "outcome": outcome, "v_bar": v, "r_bar": 0.1, "q_bar": 0.5}

    rows = [
        row("success", 1.0),
        row("success", 2.0),
        row("success", 3.0),
        row("collision", 9.0),
        row("timeout", 0.0, "none"),
    ]
    summary = {s["filter"]: s for s in aggregate(rows)}
    ocr = summary["ocr"]
    assert (
        ocr["trials"] == 4 and ocr["success"] == 0.75 and ocr["collision"] == 0.25 and ocr["timeout"] == 0.0
    )
    assert ocr["v_bar"] == pytest.approx(2.0)  # over the successful trials only
    # the Wilson interval of 3 of 4, by its formula
    assert (ocr["success_lo"], ocr["success_hi"]) == pytest.approx((0.30064, 0.95441), abs=1e-4)
    assert np.isnan(summary["none"]["v_bar"]) and summary["none"]["timeout"] == 1.0
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_multirun_jobs_report_one_table(compose_config, exported_smoke: Path, tmp_path: Path) -> None:
    # two jobs of a sweep over difficulties, sharing the output folder
    benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path, "benchmark.difficulties=[easy]"))
    summary = benchmark(
        smoke_benchmark(compose_config, exported_smoke, tmp_path, "benchmark.difficulties=[hard]")
    )
    assert {s["difficulty"] for s in summary} == {"easy", "hard"}
    report = (tmp_path / "report.md").read_text()
    assert "### easy" in report and "### hard" in report
