"""sim.benchmark.models: the same scenes on several models, with the training run as a random factor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ocr_vn.utils import wilson_interval
from sim.benchmark.models import (
    EVERY,
    ModelRun,
    check_comparable,
    crossed_bootstrap,
    main,
    model_name,
    summarize,
)
from sim.benchmark.results import TRIAL_FIELDS, write_csv

SETTINGS = {"row_format": 5, "seed": 0, "timeout": 60.0, "filters": ["ocr"], "code": {"commit": "x"}}


def _rows(collide: set[int], scenes: int = 10, filters: tuple[str, ...] = ("ocr",)) -> list[dict]:
    """Episodes of NVE on ``scenes`` easy and ``scenes`` hard scenes; scene i collides when in ``collide``."""
    rows = []
    for difficulty in ("easy", "hard"):
        for trial in range(scenes):
            for name in filters:
                index = trial + (scenes if difficulty == "hard" else 0)
                outcome = "collision" if index in collide else "success"
                rows.append({
                    "difficulty": difficulty, "trial": trial, "planner": "NVE", "policy": "agile",
                    "filter": name, "delta": 0.4, "outcome": outcome,
                })  # fmt: skip
    return rows


def _run(name: str, rows: list[dict], sha: str, **settings) -> ModelRun:
    stored = {**SETTINGS, "onnx": f"art/runs/{name}/export/ocr_vn.onnx", "model_sha256": sha, **settings}
    return ModelRun(name, Path(name), stored, rows)


def test_model_names_come_from_the_folder_above_export() -> None:
    assert model_name("artifacts/runs/seed-1/export/ocr_vn.onnx") == "seed-1"
    assert model_name("docs/results/reference/ocr_vn.onnx") == "ocr_vn"


def test_each_model_keeps_its_counts_and_every_model_adds_them() -> None:
    runs = [_run("a", _rows({0, 1}), "1"), _run("b", _rows({0, 5, 12, 15}), "2")]
    lines = summarize(runs, ("planner", "filter"), reps=200)
    a, b, every = lines
    assert (a["model"], a["episodes"], a["collision"], a["success"]) == ("a", 20, 2, 18)
    assert (b["collision"], every["model"], every["episodes"], every["collision"]) == (4, EVERY, 40, 6)
    assert a["collision_lo"] < 2 / 20 < a["collision_hi"]  # Wilson
    assert every["collision_lo"] <= 6 / 40 <= every["collision_hi"]


def test_each_model_at_its_own_calibrated_level_fills_the_same_rows() -> None:
    own = [{**row, "delta": 0.47} for row in _rows({2})]
    lines = summarize([_run("a", _rows(set()), "1"), _run("b", own, "2")], ("planner", "filter"), reps=50)
    assert [(line["model"], line["episodes"], line["collision"]) for line in lines] == [
        ("a", 20, 0),
        ("b", 20, 1),
        (EVERY, 40, 1),
    ]
    swept = [_run("a", _rows(set()), "1", deltas=[0.4]), _run("b", own, "2", deltas=[0.4])]
    with pytest.raises(ValueError, match="share no cell"):  # set levels: 0.4 and 0.47 are other cells
        summarize(swept, ("planner", "filter"), reps=50)


def test_only_the_cells_and_scenes_every_model_ran_are_compared() -> None:
    full = _rows(set(), filters=("ocr", "ocr_no_de"))
    short = [r for r in _rows({3}) if r["trial"] < 8]
    lines = summarize([_run("a", full, "1"), _run("b", short, "2")], ("planner", "filter"), reps=50)
    assert {line["filter"] for line in lines} == {"ocr"}
    assert [line["episodes"] for line in lines] == [16, 16, 32]


def test_the_interval_counts_the_spread_between_models() -> None:
    # every scene alike: only the models differ, one never collides and one always does
    outcomes, strata = np.array([[0.0] * 20, [1.0] * 20]), np.array(["easy"] * 10 + ["hard"] * 10)
    lo, hi = crossed_bootstrap(outcomes, strata, reps=500)
    assert lo == 0.0 and hi == 1.0
    # one model: the scenes alone spread it
    single = np.array([[1.0] * 2 + [0.0] * 18])
    lo, hi = crossed_bootstrap(single, strata, reps=500)
    assert 0.0 <= lo < 0.1 < hi < 0.4


def test_no_event_in_any_model_still_leaves_an_upper_bound() -> None:
    runs = [_run("a", _rows(set()), "1"), _run("b", _rows(set()), "2")]
    every = summarize(runs, ("planner", "filter"), reps=100)[-1]
    assert every["collision"] == 0 and every["collision_lo"] == 0.0
    assert every["collision_hi"] == pytest.approx(wilson_interval(0, 40)[1]) and every["collision_hi"] > 0.05


def test_the_scene_draw_is_shared_by_the_models() -> None:
    # two models that fail on the same scenes: the spread is the scenes', the same as one model's
    strata = np.array(["easy"] * 40)
    one = (np.arange(40) < 8).astype(float)[None, :]
    assert crossed_bootstrap(np.vstack([one, one]), strata, reps=400) == crossed_bootstrap(
        one, strata, reps=400
    )


def test_runs_of_other_settings_or_of_one_model_are_refused() -> None:
    with pytest.raises(ValueError, match=r"timeout: 60.0 / 30.0"):
        check_comparable([_run("a", [], "1"), _run("b", [], "2", timeout=30.0)])
    with pytest.raises(ValueError, match="the same model"):
        check_comparable([_run("a", [], "1"), _run("b", [], "1")])
    with pytest.raises(ValueError, match="--names"):
        check_comparable([_run("a", [], "1"), _run("a", [], "2")])
    check_comparable([_run("a", [], "1"), _run("b", [], "2", filters=["ocr", "none"], code={"commit": "y"})])


def _folder(root: Path, name: str, rows: list[dict], sha: str) -> Path:
    folder = root / name
    folder.mkdir()
    full = [{field: row.get(field) for field in TRIAL_FIELDS} for row in rows]
    write_csv(folder / "trials.csv", full, TRIAL_FIELDS)
    onnx = f"{root}/runs/{name}/export/ocr_vn.onnx"
    (folder / "settings.json").write_text(json.dumps({**SETTINGS, "onnx": onnx, "model_sha256": sha}))
    (folder / "calibration_levels.json").write_text(json.dumps({"deployed": 0.45}))
    calibration = root / "runs" / name / "calibration" / "calibration.json"
    calibration.parent.mkdir(parents=True)
    calibration.write_text(json.dumps({"near_boundary_mae": 0.1}))
    if name == "seed-1":  # its checkpoint beside its export, as training writes it
        checkpoint = calibration.parent.parent / "model" / "best.ckpt"
        checkpoint.parent.mkdir()
        callback = "ModelCheckpoint{'monitor': 'val/loss', 'mode': 'min'}"
        torch.save({"callbacks": {callback: {"best_model_score": torch.tensor(0.18)}}}, checkpoint)
    return folder


def test_the_command_writes_the_report_of_benchmark_folders(tmp_path: Path, capsys) -> None:
    folders = [_folder(tmp_path, "seed-0", _rows({1}), "aa"), _folder(tmp_path, "seed-1", _rows(set()), "bb")]
    main([*map(str, folders), "--out", str(tmp_path / "out")])
    report = (tmp_path / "out" / "models.md").read_text()
    assert "| NVE | ocr | seed-0 | 20 | 0.950" in report and "| NVE | ocr | **all** | 40 | 0.975" in report
    facts = json.loads((tmp_path / "out" / "models.json").read_text())["models"]
    assert [f["val_loss"] for f in facts] == [None, pytest.approx(0.18)]
    assert [(f["name"], f["delta"], f["near_boundary_mae"]) for f in facts] == [
        ("seed-0", 0.45, 0.1),
        ("seed-1", 0.45, 0.1),
    ]
    assert "report:" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([str(folders[0]), "--out", str(tmp_path / "out")])
