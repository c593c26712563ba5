"""The result files under docs/results/ and the blocks they render into the README and docs/."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
from pathlib import Path

import pytest

from ocr_vn.checkpoint import file_sha256
from ocr_vn.utils import wilson_interval
from sim.benchmark.runner import benchmark

ROOT = Path(__file__).resolve().parents[1]
SPEC = importlib.util.spec_from_file_location("results", ROOT / "docs" / "scripts" / "results.py")
results = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(results)


def test_every_marked_block_is_current(capsys) -> None:
    """The README and the docs show what the committed result files say, nothing typed by hand."""
    stale = results.render_all(check=True)
    assert stale == 0, f"stale result blocks; run `make results`:\n{capsys.readouterr().out[-6000:]}"


def test_pages_mark_the_current_results() -> None:
    text = (ROOT / "README.md").read_text()
    for name in ("train-tail", "train-timings", "table-ii", "table-iii-disc", "go1"):
        assert f"<!-- results:{name} -->" in text, name


def trial(
    planner: str, outcome: str, v_bar: float | None, stall: float | None, policy: str = "agile"
) -> dict:
    return {
        "difficulty": "hard", "planner": planner, "policy": policy, "filter": "ocr", "delta": 0.4,
        "outcome": outcome, "v_bar": v_bar, "r_bar": 0.5, "q_bar": 0.6, "stall": stall,
        "first_intervention": None, "deviation": None, "clipped": 0.0,
    }  # fmt: skip


def test_pooled_cells_weight_each_mean_by_the_episodes_it_is_over() -> None:
    trials = [
        trial("PS", "success", 1.0, 0.1),
        trial("PS", "collision", None, 0.3),
        trial("PS", "success", 2.0, None, policy="smooth"),
        trial("PS", "success", 3.0, 0.2, policy="smooth"),
        trial("PS", "success", 4.0, 0.4, policy="smooth"),
    ]
    cells = results.cells_of(trials)
    assert sorted((c["policy"], c["trials"], c["success"], c["collision"]) for c in cells) == [
        ("agile", 2, 1, 1),
        ("smooth", 3, 3, 0),
    ]
    total = results.pooled(cells)
    assert (total["trials"], total["success"], total["collision"]) == (5, 4, 1)
    # over the 4 successes, not the mean of the two cells' means (1.0 and 3.0)
    assert total["v_bar"] == pytest.approx((1 + 2 + 3 + 4) / 4)
    assert total["stall"] == pytest.approx((0.1 + 0.3 + 0.2 + 0.4) / 4)  # the episodes that define it


def test_rates_carry_their_wilson_interval() -> None:
    lo, hi = wilson_interval(3, 600)
    assert results.rate(3, 600) == f"0.005 [{lo:.3f}, {hi:.3f}]"


def test_rendering_fills_only_marked_blocks_and_is_idempotent(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setitem(results.RENDERERS, "table-ii", lambda: "| a | b |")
    text = "intro\n<!-- results:table-ii -->\nold table\n<!-- /results -->\noutro <!-- results:x --> inline\n"
    once = results.render_text(text)
    block = "<!-- results:table-ii -->\n\n| a | b |\n\n<!-- /results -->"
    assert once == f"intro\n{block}\noutro <!-- results:x --> inline\n"
    assert results.render_text(once) == once
    with pytest.raises(results.ResultsError, match="unknown results block 'tabel-ii'"):
        results.render_text("<!-- results:tabel-ii -->\n<!-- /results -->", "page.md")


def test_a_missing_result_file_names_it(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(results, "RESULTS", tmp_path)
    with pytest.raises(results.ResultsError, match="cells.csv"):
        results.RENDERERS["table-iii-disc"]()


def test_train_output_keeps_the_summary_lines() -> None:
    log = (
        "solving:  10%|#  | 1/10 [00:01<00:09]\r"
        "[2026-12-23 20:05:28,218][__main__][INFO] - best checkpoint (val/loss 0.1855): "
        "artifacts/model/best.ckpt\n"
        "Epoch 3: 100%|####| 40/40\n"
        "[2026-12-23 20:05:29,000][calibration][INFO] - deployed delta 0.4881 m (conditional score)\n"
        "deployable:  artifacts/export/ocr_vn.onnx\n"
    )
    assert results.train_output(log) == [
        "best checkpoint (val/loss 0.1855): artifacts/model/best.ckpt",
        "deployed delta 0.4881 m (conditional score)",
        "deployable:  artifacts/export/ocr_vn.onnx",
    ]


def test_collected_benchmark_agrees_with_the_benchmarks_own_summary(
    compose_config, exported_smoke: Path, tmp_path: Path, monkeypatch
) -> None:
    """Two aggregations of one real benchmark run, the benchmark's summary.csv and the collected
    cells.csv, give the same counts and means; the provenance names the model the run read."""
    folder = tmp_path / "sim"
    cfg = compose_config(
        "sim",
        [
            "experiment=smoke", f"paths.artifacts={exported_smoke}", f"benchmark.output_dir={folder}",
            "benchmark.trials=1", "benchmark.filters=[none,ocr]", "benchmark.planners=[NVE,HMN]",
        ],
    )  # fmt: skip
    summary = benchmark(cfg)
    monkeypatch.setattr(results, "RESULTS", tmp_path / "results")
    out = results.collect_benchmark("disc", folder, "python -m sim.benchmark experiment=smoke", None)
    cells = results.read_cells(out / "cells.csv")
    assert len(cells) == len(summary)
    for entry in summary:
        cell = next(c for c in cells if (c["planner"], c["filter"]) == (entry["planner"], entry["filter"]))
        assert cell["trials"] == entry["trials"]
        for outcome in results.OUTCOMES:
            assert cell[outcome] == round(entry[outcome] * entry["trials"])
        for metric in (*results.SUCCESS_METRICS, *results.TRIAL_METRICS):
            expected = entry[metric]
            if expected is None or (isinstance(expected, float) and math.isnan(expected)):
                assert cell[metric] is None
            else:
                assert cell[metric] == pytest.approx(expected, rel=1e-5)
    record = json.loads((out / "provenance.json").read_text())
    assert record["model"]["sha256"] == file_sha256(exported_smoke / "export" / "ocr_vn.onnx")
    assert record["episodes"] == sum(e["trials"] for e in summary)
    with open(out / "cells.csv", newline="") as f:
        assert list(csv.DictReader(f).fieldnames) == list(results.CELL_FIELDS)


def test_episode_differences_count_what_moved_over_the_shared_episodes(tmp_path: Path) -> None:
    from sim.benchmark.results import TRIAL_FIELDS, write_csv

    def folder(name: str, rows: list[dict]) -> Path:
        path = tmp_path / name
        path.mkdir()
        full = [{f: r.get(f) for f in TRIAL_FIELDS} for r in rows]
        write_csv(path / "trials.csv", full, TRIAL_FIELDS)
        return path

    def row(index: int, outcome: str = "success", duration: float = 5.0, name: str = "ocr") -> dict:
        return {
            "difficulty": "easy", "trial": index, "planner": "NVE", "policy": "agile", "filter": name,
            "delta": 0.4, "outcome": outcome, "duration": duration, "v_bar": 1.0, "r_bar": 0.2, "q_bar": 0.5,
        }  # fmt: skip

    base = folder("a", [row(0), row(1), row(2), row(3, name="none")])
    other = folder(
        "b", [row(0), row(1, duration=5.5), row(2, "collision"), row(3, "collision", name="none"), row(9)]
    )
    d = results.episode_differences(base, other, ["ocr"])
    assert (d["episodes"], d["outcome_differs"], d["trajectory_differs"]) == (3, 1, 2)
    assert results.episode_differences(base, other, None)["outcome_differs"] == 2
