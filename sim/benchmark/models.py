"""``python -m sim.benchmark.models``: the same scenes benchmarked on several models as one report.

    python -m sim.benchmark.models --out artifacts/seeds artifacts/sim artifacts/runs/seed-1/sim ...

Each folder is one ``sim.benchmark`` run of one model (a training seed's, say) on the same scenes
and settings. The report gives, per row (``--group``, by default controller x filter, pooled over
the low-level policies and the difficulties as Table III is), each model's outcome rates with their
95 % Wilson intervals (the sampling unit: one episode), and the rate over every model with a 95 %
interval that treats both the training run and the scene as random: a crossed bootstrap that
resamples the models and, within each difficulty, the scenes, and keeps each scene's pairing across
models (every model ran it), widened where needed to the Wilson interval of the pooled episodes.
With three models that interval is wide; it is what three training runs can tell.

Writes ``models.csv`` (one line per row and model, and one per row for every model together),
``models.json`` (each model's file, sha256, deployed delta and near-boundary MAE) and ``models.md``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ocr_vn.utils import atomic_write_text, wilson_interval
from sim.benchmark.results import read_csv, write_csv

RATES = ("success", "collision", "timeout", "fall")
# what may differ between the runs of two models: the file, its checksum and the code's version; the
# filters, planners and policies a run chose (and so the policies' profiles) decide only which rows
# the runs share
PER_MODEL = ("onnx", "model_sha256", "code", "filters", "planners", "policies", "profiles")
EVERY = "all"
REPS = 2000


@dataclass(frozen=True)
class ModelRun:
    """One model's benchmark folder: its name, settings and episodes."""

    name: str
    folder: Path
    settings: dict[str, Any]
    rows: list[dict[str, Any]]

    @classmethod
    def read(cls, folder: Path, name: str | None = None) -> ModelRun:
        folder = Path(folder)
        if not (folder / "trials.csv").is_file():
            raise FileNotFoundError(f"{folder} has no trials.csv: run `python -m sim.benchmark` into it")
        settings = json.loads((folder / "settings.json").read_text())
        if settings.get("model_sha256") is None:
            raise ValueError(f"{folder} ran no filter that reads a model: nothing differs between models")
        return cls(name or model_name(settings["onnx"]), folder, settings, read_csv([folder / "trials.csv"]))

    def facts(self) -> dict[str, Any]:
        """The model's file, sha256 and deployed delta; its near-boundary MAE and its best val/loss
        where its calibration and checkpoint lie beside its export (``<trained>/calibration/``,
        ``<trained>/model/best.ckpt``)."""
        levels = self.folder / "calibration_levels.json"
        trained = Path(self.settings["onnx"]).parent.parent
        calibration = trained / "calibration" / "calibration.json"
        mae = json.loads(calibration.read_text())["near_boundary_mae"] if calibration.is_file() else None
        return {
            "name": self.name,
            "folder": str(self.folder),
            "onnx": self.settings["onnx"],
            "sha256": self.settings["model_sha256"],
            "delta": json.loads(levels.read_text())["deployed"] if levels.is_file() else None,
            "near_boundary_mae": mae,
            "val_loss": best_val_loss(trained / "model" / "best.ckpt"),
        }


def best_val_loss(checkpoint: Path) -> float | None:
    """The best val/loss that Lightning's ModelCheckpoint recorded in ``checkpoint`` (None without
    the file)."""
    if not checkpoint.is_file():
        return None
    import torch

    callbacks = torch.load(checkpoint, map_location="cpu", weights_only=True).get("callbacks", {})
    scores = [v["best_model_score"] for k, v in callbacks.items() if k.startswith("ModelCheckpoint")]
    return float(scores[0]) if scores and scores[0] is not None else None


def model_name(onnx: str) -> str:
    """``seed-1`` for ``.../runs/seed-1/export/ocr_vn.onnx``: the folder above ``export``."""
    path = Path(onnx)
    return path.parent.parent.name if path.parent.name == "export" else path.stem


def check_comparable(runs: list[ModelRun]) -> None:
    """Every run must share the settings that change a trajectory, and be of a distinct model."""
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        raise ValueError(f"two folders carry one name ({names}); pass --names")
    shas = [r.settings["model_sha256"] for r in runs]
    if len(set(shas)) != len(shas):
        raise ValueError(f"two folders benchmark the same model (sha256 {shas}): a model counts once")
    first = runs[0]
    for run in runs[1:]:
        keys = (first.settings.keys() | run.settings.keys()) - set(PER_MODEL)
        differ = sorted(k for k in keys if first.settings.get(k) != run.settings.get(k))
        if differ:
            named = "; ".join(f"{k}: {first.settings.get(k)!r} / {run.settings.get(k)!r}" for k in differ)
            raise ValueError(f"{first.folder} and {run.folder} ran other settings ({named})")


def shared_rows(runs: list[ModelRun]) -> dict[str, dict[tuple, str]]:
    """Per model, ``{(difficulty, trial, planner, policy, filter, delta): outcome}`` over the
    episodes whose cell every model ran, on the scenes every model ran. The delta is part of a
    cell only where the runs set their levels (``benchmark.deltas``); at the calibrated level each
    model runs its own, and the key holds None."""
    by_delta = runs[0].settings.get("deltas") is not None

    def _cell(row: dict[str, Any]) -> tuple:
        return (row["planner"], row["policy"], row["filter"], row["delta"] if by_delta else None)

    cells = set.intersection(*({_cell(r) for r in run.rows} for run in runs))
    scenes = set.intersection(*({(r["difficulty"], r["trial"]) for r in run.rows} for run in runs))
    if not cells or not scenes:
        raise ValueError(f"the folders share no cell and scene: {[str(r.folder) for r in runs]}")
    shared = {}
    for run in runs:
        shared[run.name] = {
            (r["difficulty"], r["trial"], *_cell(r)): r["outcome"]
            for r in run.rows
            if _cell(r) in cells and (r["difficulty"], r["trial"]) in scenes
        }
    return shared


def crossed_bootstrap(
    outcomes: np.ndarray, strata: np.ndarray, reps: int = REPS, seed: int = 0
) -> tuple[float, float]:
    """95 % interval of the mean of ``outcomes`` (models x scenes, 0/1 or a per-scene mean), with
    the models resampled and the scenes resampled within each stratum (``strata``: one label per
    scene), the same scene draw for every model drawn."""
    rng = np.random.default_rng(seed)
    models = outcomes.shape[0]
    groups = [np.flatnonzero(strata == s) for s in np.unique(strata)]
    means = np.empty(reps)
    for k in range(reps):
        m = rng.integers(0, models, models)
        s = np.concatenate([g[rng.integers(0, len(g), len(g))] for g in groups])
        means[k] = outcomes[np.ix_(m, s)].mean()
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def envelope(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """The smallest interval holding both: a percentile bootstrap cannot reach past the rates it
    resamples (no collision in any episode gives [0, 0]), so every model's line takes the wider of
    its bootstrap interval and the Wilson interval of its pooled episodes, bound by bound."""
    return min(a[0], b[0]), max(a[1], b[1])


def summarize(runs: list[ModelRun], group: tuple[str, ...], reps: int = REPS) -> list[dict[str, Any]]:
    """Per row of ``group`` (``planner``, ``policy``, ``filter``, ``delta``, ``difficulty``): one
    line per model with each outcome's count and Wilson interval, then one line for every model
    together with the crossed bootstrap's interval of the rate (``envelope``)."""
    shared = shared_rows(runs)
    names = [r.name for r in runs]
    position_of = {"difficulty": 0, "planner": 2, "policy": 3, "filter": 4, "delta": 5}
    unknown = sorted(set(group) - position_of.keys())
    if unknown:
        raise ValueError(f"--group {unknown} not found; available: {sorted(position_of)}")
    by_row: dict[tuple, list[tuple]] = {}
    for key in shared[names[0]]:
        by_row.setdefault(tuple(key[position_of[g]] for g in group), []).append(key)
    lines: list[dict[str, Any]] = []
    # rows by each field's values in the order the first folder ran them (PS, NVE, HMN)
    seen = [list(dict.fromkeys(label[i] for label in by_row)) for i in range(len(group))]
    order = sorted(by_row, key=lambda label: [seen[i].index(v) for i, v in enumerate(label)])
    for label in order:
        keys = by_row[label]
        scenes = sorted({k[:2] for k in keys})
        column = {scene: j for j, scene in enumerate(scenes)}
        strata = np.array([scene[0] for scene in scenes])
        per_scene = np.bincount([column[k[:2]] for k in keys], minlength=len(scenes))
        base = dict(zip(group, label, strict=True))
        model_lines = [{**base, "model": name, "episodes": len(keys)} for name in names]
        every = {**base, "model": EVERY, "episodes": len(keys) * len(names)}
        for outcome in RATES:
            hits = np.zeros((len(names), len(scenes)))
            for i, name in enumerate(names):
                for k in keys:
                    hits[i, column[k[:2]]] += shared[name][k] == outcome
            for line, count in zip(model_lines, hits.sum(axis=1).astype(int), strict=True):
                line[outcome] = int(count)
                line[f"{outcome}_lo"], line[f"{outcome}_hi"] = wilson_interval(int(count), len(keys))
            every[outcome] = int(hits.sum())
            every[f"{outcome}_lo"], every[f"{outcome}_hi"] = envelope(
                crossed_bootstrap(hits / per_scene, strata, reps),
                wilson_interval(int(hits.sum()), len(keys) * len(names)),
            )
        lines += [*model_lines, every]
    return lines


def _rate(line: dict[str, Any], outcome: str) -> str:
    return (
        f"{line[outcome] / line['episodes']:.3f} [{line[f'{outcome}_lo']:.3f}, {line[f'{outcome}_hi']:.3f}]"
    )


def markdown(facts: list[dict[str, Any]], lines: list[dict[str, Any]], group: tuple[str, ...]) -> str:
    """The report: the models (``ModelRun.facts``), then per row each model's rates and every
    model's together."""
    text = [
        "# The same scenes on several models",
        "",
        "| model | sha256 | val/loss | delta (m) | near-boundary MAE (m) | folder |",
        "| --- | --- | ---: | ---: | ---: | --- |",
        *(
            f"| {f['name']} | `{f['sha256'][:12]}` | {_number(f['val_loss'])} | {_number(f['delta'])} | "
            f"{_number(f['near_boundary_mae'])} | {f['folder']} |"
            for f in facts
        ),
        "",
        f"| {' | '.join(group)} | model | n | success | collision | timeout | fall |",
        "| --- " * (len(group) + 6) + "|",
    ]
    for line in lines:
        labels = " | ".join(str(line[g]) for g in group)
        model = f"**{EVERY}**" if line["model"] == EVERY else line["model"]
        rates = " | ".join(_rate(line, o) for o in RATES)
        text.append(f"| {labels} | {model} | {line['episodes']} | {rates} |")
    text += [
        "",
        "n counts episodes (one scene x controller x filter each). A model's rates carry 95 % Wilson "
        f"intervals over its episodes; the **{EVERY}** line's rates carry a 95 % crossed-bootstrap "
        f"interval ({REPS} resamples of the models and, within each difficulty, of the scenes), "
        "which counts the training run as a random factor, widened where needed to the Wilson interval "
        "of the pooled episodes (a bootstrap of no events gives [0, 0]).",
    ]
    return "\n".join(text) + "\n"


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def write_outputs(
    out: Path, facts: list[dict[str, Any]], lines: list[dict[str, Any]], group: tuple[str, ...]
) -> str:
    """``models.csv``, ``models.json`` and ``models.md`` under ``out``; returns the report."""
    out.mkdir(parents=True, exist_ok=True)
    fields = [*group, "model", "episodes", *(f for o in RATES for f in (o, f"{o}_lo", f"{o}_hi"))]
    write_csv(out / "models.csv", lines, fields)
    record = {"group": list(group), "reps": REPS, "models": facts}
    atomic_write_text(out / "models.json", json.dumps(record, indent=2) + "\n")
    report = markdown(facts, lines, group)
    atomic_write_text(out / "models.md", report)
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m sim.benchmark.models", description=__doc__.split("\n\n")[0].split(": ", 1)[1]
    )
    parser.add_argument("folders", nargs="+", type=Path, help="benchmark folders, one model each")
    parser.add_argument("--out", type=Path, required=True, help="where models.csv, .json and .md go")
    parser.add_argument("--names", help="comma-separated model names (default: the folder above export/)")
    parser.add_argument(
        "--group", default="planner,filter", help="the row: planner, policy, filter, delta, difficulty"
    )
    args = parser.parse_args(argv)
    names = args.names.split(",") if args.names else [None] * len(args.folders)
    if len(names) != len(args.folders):
        parser.error(f"--names has {len(names)} names for {len(args.folders)} folders")
    if len(args.folders) < 2:
        parser.error("give at least two folders: one model has no spread to report")
    runs = [ModelRun.read(folder, name) for folder, name in zip(args.folders, names, strict=True)]
    check_comparable(runs)
    group = tuple(args.group.split(","))
    lines = summarize(runs, group)
    facts = [r.facts() for r in runs]  # reads each model's checkpoint and calibration once
    print(write_outputs(args.out, facts, lines, group), end="")
    print(f"report: {args.out / 'models.md'}")


if __name__ == "__main__":
    main()
