"""The result files under ``docs/results/`` and the marked blocks they render into the README and docs/.

    python docs/scripts/results.py             # render every marked block in place (make results)
    python docs/scripts/results.py --check     # exit 1 with the diff if a block is stale (make results-check)
    python docs/scripts/results.py collect-benchmark disc artifacts/sim --command "make sim"
    python docs/scripts/results.py collect-benchmark go1 artifacts/sim_legged --command "..."
    python docs/scripts/results.py collect-calibration artifacts/calibration --command "make train"
    python docs/scripts/results.py collect-train train.log --command "make train"
    python docs/scripts/results.py collect-bench bench.log --command "make bench"
    python docs/scripts/results.py collect-models seeds/disc artifacts/seeds --command "make seeds"
    python docs/scripts/results.py collect-diff rounding/delta-shift A B --what "..." --command "..."
    python docs/scripts/results.py collect-moving moving/disc artifacts/sim_moving --command "..."
    python docs/scripts/results.py print artifacts/sim [--legged]   # the tables of any benchmark folder

A block is a pair of lines ``<!-- results:NAME -->`` and ``<!-- /results -->`` in a Markdown file; the
renderer replaces what lies between them with the table ``RENDERERS[NAME]`` makes from the result
files. Each ``collect-*`` command copies what a tool wrote into a small file under ``docs/results/``
with its provenance (``provenance.json``: the command, the commit, the model's sha256 and delta, the CPU
and its instruction-set class, the precision and the versions of the packages the figures depend on),
so every table in the pages can be rebuilt from committed files and traced to the run that made it.

The benchmark's sampling unit is one episode (one scene x controller x filter); every rate carries its
95 % Wilson interval.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import importlib.metadata
import json
import math
import os
import platform
import re
import subprocess
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ocr_vn.utils import atomic_write_text, wilson_interval  # noqa: E402

RESULTS = ROOT / "docs" / "results"
PAGES = ("README.md", "docs")
BLOCK = re.compile(r"(<!-- results:(?P<name>[a-z0-9-]+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.DOTALL)
OUTCOMES = ("success", "collision", "timeout", "fall")
CELL_KEYS = ("difficulty", "planner", "policy", "filter", "delta")
# means per cell: over the successful episodes (paper VI-C) or over the episodes that define them
SUCCESS_METRICS = ("v_bar", "r_bar", "q_bar")
TRIAL_METRICS = ("stall", "first_intervention", "deviation", "clipped", "overspeed", "excess_speed")
CELL_FIELDS = (
    *CELL_KEYS, "trials", *OUTCOMES, *SUCCESS_METRICS,
    *(f for key in TRIAL_METRICS for f in (key, f"{key}_n")),
)  # fmt: skip
GOAL_PLANNERS = ("PS", "NVE", "ABS")
OPERATOR_PLANNERS = ("HMN",)
FILTER_NAMES = {
    "none": "no filter",
    "abs": "ABS",
    "ocr": "OCR",
    "ocr_no_de": "OCR\\DE",
    "ocr_no_cal": "OCR\\C",
    "oracle": "oracle (exact grid)",
    "oracle_fixed": "oracle, no estimator",
    "cbf": "CBF",
    "ocr_cone": "OCR, front cone",
    "ocr_cone_no_cal": "OCR\\C, front cone",
}
# the hand-designed families' benchmarks: their folders under docs/results/families
FAMILY_RUNS = ("maze-disc", "indoor-disc", "push-disc", "maze-go1", "indoor-go1", "push-go1", "rough-go1")
CORRIDOR_SETTINGS = ("ocr", "ocr_no_cal", "ocr_cone", "ocr_cone_no_cal")
PAPER_FILTERS = {
    "none": "No Filter", "ocr": "OCR (ours)", "ocr_no_de": "OCR \\ DE", "ocr_no_cal": "OCR \\ C",
    "abs": "ABS",
}  # fmt: skip
PAPER_CONTROLLERS = {"ABS": "ABS-Agile"}  # the paper's names of our planners where they differ
VERSIONED = (
    "numpy", "torch", "onnxruntime", "mujoco", "jax", "hj-reachability", "lightning", "numba",
    "stable-baselines3",
)  # fmt: skip


class ResultsError(RuntimeError):
    """A result file is missing or a block cannot be rendered; the message says which and how to fix it."""


# ---------------------------------------------------------------------------------------------- files


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ResultsError(f"no result file {_shown(path)}; see `python {_script()} --help`")
    return json.loads(path.read_text())


def _script() -> str:
    return str(Path(__file__).resolve().relative_to(ROOT))


def _shown(path: Path) -> str:
    """``path`` relative to the repository when it lies in it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def read_cells(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``cells.csv``: labels as str, counts as int, means as float (None where empty)."""
    if not path.is_file():
        raise ResultsError(f"no result file {_shown(path)}; run `python {_script()} collect-benchmark`")
    counts = {"trials", *OUTCOMES, *(f"{k}_n" for k in TRIAL_METRICS)}
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            typed: dict[str, Any] = {}
            for key, value in row.items():
                if key in CELL_KEYS[:4]:
                    typed[key] = value
                elif value == "":
                    typed[key] = None
                else:
                    typed[key] = int(value) if key in counts else float(value)
            rows.append(typed)
    return rows


# ---------------------------------------------------------------------------------------------- provenance


def cpu() -> dict[str, str]:
    """This machine's CPU model and instruction-set class (AMX; AVX-512 with bf16; AVX-512; AVX2)."""
    model, flags = platform.processor() or "unknown", set()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name") and model in ("unknown", "", "x86_64"):
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    if "amx_bf16" in flags:
        isa = "AMX"
    elif "avx512_bf16" in flags:
        isa = "AVX-512 with bf16"
    elif "avx512f" in flags:
        isa = "AVX-512"
    elif "avx2" in flags:
        isa = "AVX2"
    else:
        isa = platform.machine()
    return {"model": model, "isa": isa}


def versions() -> dict[str, str]:
    found = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return found


def model_facts(onnx: Path) -> dict[str, Any]:
    """The exported model's sha256, deployed delta and calibration, and training precision."""
    from ocr_vn.runtime import ValueFunction
    from ocr_vn.utils import file_sha256

    value_function = ValueFunction.load(onnx)
    calibration = value_function.spec.calibration
    facts: dict[str, Any] = {
        "file": onnx.name,
        "sha256": file_sha256(onnx),
        "delta": value_function.delta,
        "score": None if calibration is None else calibration.score,
        "eps": None if calibration is None else calibration.eps,
    }
    checkpoint = onnx.parent.parent / "model" / "best.ckpt"
    if checkpoint.is_file():
        import torch

        hyper = torch.load(checkpoint, map_location="cpu", weights_only=True)["hyper_parameters"]
        # the precision that ran ("32" or "bf16"): model.precision=auto resolves it per CPU
        facts["precision"] = {"32": "float32"}.get(str(hyper.get("precision")), str(hyper.get("precision")))
    return facts


def provenance(command: str, commit: str | None, onnx: Path | None, **extra: Any) -> dict[str, Any]:
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    record: dict[str, Any] = {
        "command": command,
        "commit": commit or head,
        "cpu": cpu(),
        "versions": versions(),
    }
    if onnx is not None and onnx.is_file():
        record["model"] = model_facts(onnx)
    record.update(extra)
    return record


# ---------------------------------------------------------------------------------------------- collect


def cells_of(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (difficulty, planner, policy, filter, delta): the episode count, the count of each outcome,
    the success metrics' means over the successful episodes and the trial metrics' means (with their
    counts) over the episodes that define them."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in trials:
        groups.setdefault(tuple(row.get(k) for k in CELL_KEYS), []).append(row)
    cells = []
    for key, members in groups.items():
        cell: dict[str, Any] = dict(zip(CELL_KEYS, key, strict=True))
        cell["trials"] = len(members)
        for outcome in OUTCOMES:
            cell[outcome] = sum(m["outcome"] == outcome for m in members)
        successes = [m for m in members if m["outcome"] == "success"]
        for metric in SUCCESS_METRICS:
            cell[metric] = _mean([m.get(metric) for m in successes])[0]
        for metric in TRIAL_METRICS:
            cell[metric], cell[f"{metric}_n"] = _mean([m.get(metric) for m in members])
        cells.append(cell)
    return cells


def _mean(values: Iterable[float | None]) -> tuple[float | None, int]:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return (sum(finite) / len(finite) if finite else None), len(finite)


def benchmark_folder(folder: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """A ``sim.benchmark`` output folder's trials and stored settings."""
    from sim.benchmark.results import read_csv

    trials_file = folder / "trials.csv"
    if not trials_file.is_file():
        raise ResultsError(f"{trials_file} does not exist: run the benchmark into {folder} first")
    return read_csv([trials_file]), json.loads((folder / "settings.json").read_text())


def write_settings_and_provenance(
    out: Path, settings: dict[str, Any], command: str, commit: str | None, episodes: int
) -> None:
    """A collected benchmark's settings.json and provenance.json under ``out``."""
    atomic_write_text(out / "settings.json", json.dumps(settings, indent=2) + "\n")
    onnx = Path(settings["onnx"]) if settings.get("onnx") else None
    record = provenance(command, commit, onnx, episodes=episodes)
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=2) + "\n")


def collect_benchmark(name: str, folder: Path, command: str, commit: str | None) -> Path:
    """``folder``'s trials (a ``sim.benchmark`` output) as ``docs/results/<name>/``: cells.csv, the
    benchmark's settings.json and provenance.json."""
    from sim.benchmark.results import write_csv

    trials, settings = benchmark_folder(folder)
    out = RESULTS / name
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "cells.csv", sorted(cells_of(trials), key=_cell_order), CELL_FIELDS)
    write_settings_and_provenance(out, settings, command, commit, len(trials))
    return out


ABS_TRAIN_FILES = ("curves.csv", "reach_avoid_fit.csv", "summary.json", "settings.json")


def collect_abs_train(folder: Path, command: str, commit: str | None, seconds: float | None) -> Path:
    """A trained ABS folder (``python -m sim.abs_baseline``) as ``docs/results/abs/train/``: its
    learning curve, the reach-avoid fit's errors, its summary and settings, and provenance.json
    (with the command's wall time, when given)."""
    out = RESULTS / "abs" / "train"
    out.mkdir(parents=True, exist_ok=True)
    for name in ABS_TRAIN_FILES:
        if not (folder / name).is_file():
            raise ResultsError(f"{folder / name} does not exist: train the ABS baseline into {folder} first")
        atomic_write_text(out / name, (folder / name).read_text())
    extra = {"cores": os.cpu_count(), **({"seconds": seconds} if seconds is not None else {})}
    record = provenance(command, commit, None, **extra)
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=2) + "\n")
    return out


def render_abs_training() -> str:
    """The ABS baseline's training: its stages' sizes and times, and the policy's last rates."""
    folder = RESULTS / "abs" / "train"
    summary, settings = _read_json(folder / "summary.json"), _read_json(folder / "settings.json")
    policy, reach = summary["policy"], summary["reach_avoid"]
    record = _read_json(folder / "provenance.json")
    lines = [
        "| stage | size | time | result |",
        "| --- | --- | --- | --- |",
        f"| ABS-Agile (PPO, {settings['policy']['envs']} environments) | {policy['timesteps']:,} decisions, "
        f"{policy['episodes']:,} episodes | {_duration(policy['seconds'])} | the last 200 training episodes: "
        f"success {policy['final_success']:.2f}, collision {policy['final_collision']:.2f} |",
        f"| reach-avoid network (rollouts and fit) | {settings['reach_avoid']['episodes']:,} rollouts, "
        f"{reach['samples']:,} samples ({reach['holds']:,} held twists) | {_duration(reach['seconds'])} | "
        f"held-out rollouts: mean squared error {reach['validation_mse']:.4f} m^2 "
        f"({reach['validation_mse_holds']:.4f} on the held twists) |",
        "",
        f"On {record['cpu']['model']} ({record['cpu']['isa']}), {record['cores']} cores; "
        f"`{record['command']}` at commit "
        f"`{_short(record['commit'])}`; stable-baselines3 {record['versions']['stable-baselines3']}. "
        "Files: `docs/results/abs/train/`.",
    ]
    return "\n".join(lines)


def plot_abs_training(folder: Path, path: Path) -> None:
    """The ABS baseline's training: the policy's windowed success and collision rates over the
    decisions (left), the reach-avoid fit's errors over the epochs (right)."""
    from matplotlib.figure import Figure

    curve, fit = (
        list(csv.DictReader((folder / name).open())) for name in ("curves.csv", "reach_avoid_fit.csv")
    )
    fig = Figure(figsize=(9.0, 3.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    steps = [float(r["timesteps"]) for r in curve]
    for key, color in (("success", "C2"), ("collision", "C3"), ("timeout", "C7")):
        left.plot(steps, [float(r[key]) for r in curve], color=color, label=key)
    left.set_xlabel("PPO decisions (0.1 s each)")
    left.set_ylabel("rate over the last 200 episodes")
    left.set_ylim(0, 1)
    left.legend(fontsize=8)
    left.set_title("ABS-Agile", fontsize=10)
    epochs = [int(r["epoch"]) for r in fit]
    for key, label in (("train_mse", "fit"), ("validation_mse", "held-out rollouts"),
                       ("validation_mse_holds", "held-out, held twists")):  # fmt: skip
        right.plot(epochs, [float(r[key]) for r in fit], label=label)
    right.set_yscale("log")
    right.set_xlabel("epoch")
    right.set_ylabel("mean squared error (m^2)")
    right.legend(fontsize=8)
    right.set_title("reach-avoid network", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


MOVING_FIELDS = (
    "difficulty", "trial", "planner", "policy", "filter", "outcome", "contact_speed", "clipped",
    "obstacle_speed", "drop_gap",
)  # fmt: skip


def collect_moving(name: str, folder: Path, command: str, commit: str | None) -> Path:
    """A moving-obstacle benchmark folder (``sim=moving``, ``sim=legged_moving``) as
    ``docs/results/<name>/``: its episodes' rows (the fields ``sim.benchmark.moving`` reads),
    ``stopping.json``, settings.json and provenance.json."""
    from sim.benchmark.results import write_csv

    trials, settings = benchmark_folder(folder)
    if settings.get("family") != "moving":
        raise ResultsError(f"{folder} holds family {settings.get('family', 'table_iii')!r}, not moving")
    out = RESULTS / name
    out.mkdir(parents=True, exist_ok=True)
    rows = [{k: t.get(k) for k in MOVING_FIELDS} for t in trials]
    write_csv(
        out / "trials.csv", sorted(rows, key=lambda r: tuple(str(r[k]) for k in EPISODE_KEYS)), MOVING_FIELDS
    )
    atomic_write_text(out / "stopping.json", (folder / "stopping.json").read_text())
    write_settings_and_provenance(out, settings, command, commit, len(trials))
    return out


def moving_block(name: str, part: str) -> str:
    """One table of ``docs/results/<name>`` (a ``collect-moving`` folder) with its provenance:
    ``people`` (goal seekers up to 0.8 m/s), ``speed`` (collisions by the people's speed),
    ``boxdrop`` (contact-free by the box's gap) or ``summary`` (one row per filter)."""
    from sim.benchmark import moving
    from sim.benchmark.results import read_csv

    rows = read_csv([RESULTS / name / "trials.csv"])
    tables = {
        "people": lambda: moving.people_table(rows),
        "speed": lambda: moving.speed_table(rows),
        "boxdrop": lambda: moving.gap_table(rows, _read_json(RESULTS / name / "stopping.json")),
        "summary": lambda: moving.summary_table(rows, _read_json(RESULTS / name / "stopping.json")),
    }
    return "\n".join([*tables[part](), "", provenance_line(name)]).rstrip("\n")


EPISODE_KEYS = ("difficulty", "trial", "planner", "policy", "filter")
TRAJECTORY_FIELDS = ("outcome", "duration", "v_bar", "r_bar", "q_bar")


def episode_differences(base: Path, other: Path, filters: list[str] | None) -> dict[str, Any]:
    """Episode by episode over what two benchmark folders both ran (keyed by scene, controller,
    policy and filter, not by delta): how many episodes end otherwise, and how many differ in any
    of ``TRAJECTORY_FIELDS``."""
    from sim.benchmark.results import read_csv

    def episodes(folder: Path) -> dict[tuple, dict[str, Any]]:
        if not (folder / "trials.csv").is_file():
            raise ResultsError(
                f"{folder / 'trials.csv'} does not exist: run the benchmark into {folder} first"
            )
        rows = read_csv([folder / "trials.csv"])
        return {
            tuple(r[k] for k in EPISODE_KEYS): r for r in rows if filters is None or r["filter"] in filters
        }

    a, b = episodes(base), episodes(other)
    shared = sorted(a.keys() & b.keys())
    if not shared:
        raise ResultsError(f"{base} and {other} share no episode")
    return {
        "base": str(base),
        "other": str(other),
        "filters": filters,
        "episodes": len(shared),
        "outcome_differs": sum(a[k]["outcome"] != b[k]["outcome"] for k in shared),
        "trajectory_differs": sum(any(a[k][f] != b[k][f] for f in TRAJECTORY_FIELDS) for k in shared),
    }


def collect_diff(
    name: str, base: Path, other: Path, filters: list[str] | None, what: str, command: str, commit: str | None
) -> Path:
    """Two benchmark folders' episode differences (``episode_differences``) as
    ``docs/results/<name>/diff.json`` with what was compared, and provenance.json."""
    out = RESULTS / name
    out.mkdir(parents=True, exist_ok=True)
    record = {"compared": what, **episode_differences(base, other, filters)}
    atomic_write_text(out / "diff.json", json.dumps(record, indent=2) + "\n")
    atomic_write_text(out / "provenance.json", json.dumps(provenance(command, commit, None), indent=2) + "\n")
    return out


def diff_table(names: tuple[str, ...]) -> list[str]:
    """One row per ``docs/results/<name>/diff.json``: what was compared and how many episodes moved."""
    lines = [
        "| compared | shared episodes | outcome differs | duration, v_bar, r_bar or q_bar differs |",
        "| --- | --- | --- | --- |",
    ]
    for name in names:
        d = _read_json(RESULTS / name / "diff.json")
        lines.append(
            f"| {d['compared']} | {d['episodes']:,} | {d['outcome_differs']} | {d['trajectory_differs']} |"
        )
    lines += ["", *(provenance_line(name) for name in names)]
    return lines


def collect_models(name: str, folder: Path, command: str, commit: str | None) -> Path:
    """``folder``'s report over several models (a ``sim.benchmark.models`` output) as
    ``docs/results/<name>/``: models.csv, models.json and provenance.json."""
    sources = [folder / "models.csv", folder / "models.json"]
    for source in sources:
        if not source.is_file():
            raise ResultsError(
                f"{source} does not exist: run `python -m sim.benchmark.models --out {folder}` first"
            )
    out = RESULTS / name
    out.mkdir(parents=True, exist_ok=True)
    for source in sources:
        atomic_write_text(out / source.name, source.read_text())
    record = provenance(command, commit, None)
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=2) + "\n")
    return out


def _cell_order(cell: dict[str, Any]) -> tuple:
    from sim.benchmark.conditions import FAMILIES

    order = [v for family in FAMILIES.values() for v in family.variants]  # Table III's difficulties first
    return (
        order.index(cell["difficulty"]),
        cell["planner"],
        cell["policy"],
        cell["filter"],
        cell["delta"] or 0,
    )


def collect_calibration(folder: Path, command: str, commit: str | None, onnx: Path | None) -> Path:
    """``folder/calibration.json`` (a ``python -m calibration`` output) as ``docs/results/calibration/``."""
    source = folder / "calibration.json"
    if not source.is_file():
        raise ResultsError(f"{source} does not exist: run `make train` (or `python -m calibration`) first")
    out = RESULTS / "calibration"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "calibration.json", source.read_text())
    record = provenance(command, commit, onnx)
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=2) + "\n")
    return out


# the lines of `make train` a user reads at the end (progress bars and Hydra's log prefixes dropped)
_TRAIN_LINES = re.compile(
    r"^(val/|best checkpoint|paper |clipped |joint |conditional |deployed delta|test split|check |wrote |"
    r"data: |model: |calibration: |deployable: )"
)
_LOG_PREFIX = re.compile(r"^\[[0-9-]+ [0-9:,]+\]\[[^\]]+\]\[[A-Z]+\] - ")


def train_output(log: str) -> list[str]:
    """The summary lines of a ``make train`` log: metrics, calibration levels, export checks, paths."""
    lines = []
    for raw in log.replace("\r", "\n").splitlines():
        line = _LOG_PREFIX.sub("", raw).rstrip()
        if _TRAIN_LINES.match(line):
            lines.append(line)
    return lines


def collect_train(
    log_file: Path, command: str, commit: str | None, onnx: Path | None, seconds: float | None
) -> Path:
    """The summary lines of a ``make train`` log as ``docs/results/train/output.txt`` and its timing."""
    lines = train_output(log_file.read_text(errors="replace"))
    if not any(line.startswith("deployable: ") for line in lines):
        raise ResultsError(f"{log_file} is not the log of a finished `make train` (no 'deployable:' line)")
    out = RESULTS / "train"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "output.txt", "\n".join(lines) + "\n")
    record = provenance(command, commit, onnx, seconds=seconds)
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=2) + "\n")
    return out


def collect_bench(
    log_file: Path, command: str, commit: str | None, onnx: Path | None, name: str = "bench"
) -> Path:
    """A ``make bench`` log (``== bench/<script>`` headers, then each script's figures) as
    ``docs/results/<name>/<script>.txt`` with one provenance file (``bench``: the performance page's)."""
    out = RESULTS / name
    out.mkdir(parents=True, exist_ok=True)
    sections: dict[str, list[str]] = {}
    current = None
    for raw in log_file.read_text(errors="replace").replace("\r", "\n").splitlines():
        header = re.match(r"^== bench/(bench_\w+)\.py$", raw)
        if header:
            current = header.group(1)
            sections[current] = []
        elif current is not None and raw.strip() and not re.search(r"\d+%\|", raw):
            sections[current].append(_LOG_PREFIX.sub("", raw.rstrip()))
    if not sections:
        raise ResultsError(f"{log_file} holds no '== bench/bench_<name>.py' section")
    for name, lines in sections.items():
        atomic_write_text(out / f"{name}.txt", "\n".join(lines) + "\n")
    record = provenance(command, commit, onnx, scripts=sorted(sections))
    atomic_write_text(out / "provenance.json", json.dumps(record, indent=2) + "\n")
    return out


# ---------------------------------------------------------------------------------------------- render


def rate(count: int, n: int) -> str:
    """``p [lo, hi]``: a rate with its 95 % Wilson interval."""
    lo, hi = wilson_interval(count, n)
    return f"{count / n:.3f} [{lo:.3f}, {hi:.3f}]"


def pooled(cells: list[dict[str, Any]]) -> dict[str, Any]:
    """Cells summed: counts added, means weighted by the episodes each is over."""
    total: dict[str, Any] = {"trials": sum(c["trials"] for c in cells)}
    for outcome in OUTCOMES:
        total[outcome] = sum(c[outcome] for c in cells)
    for metric in SUCCESS_METRICS:
        total[metric] = _weighted([(c[metric], c["success"]) for c in cells])
    for metric in TRIAL_METRICS:  # a metric newer than a cells.csv is missing from it
        total[metric] = _weighted([(c.get(metric), c.get(f"{metric}_n", 0)) for c in cells])
    return total


def _weighted(pairs: list[tuple[float | None, int]]) -> float | None:
    pairs = [(v, n) for v, n in pairs if v is not None and n]
    weight = sum(n for _, n in pairs)
    return sum(v * n for v, n in pairs) / weight if weight else None


def _number(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _filters(cells: list[dict[str, Any]]) -> list[str]:
    present = {c["filter"] for c in cells}
    return [name for name in FILTER_NAMES if name in present]


def _short(commit: str) -> str:
    return commit[:7]


def provenance_line(name: str) -> str:
    record = _read_json(RESULTS / name / "provenance.json")
    model = record.get("model")
    parts = [f"`{record['command']}` at commit `{_short(record['commit'])}`"]
    if model:
        precision = f", trained in {model['precision']}" if model.get("precision") else ""
        parts.append(
            f"model `{model['file']}` sha256 `{model['sha256'][:12]}`, delta {model['delta']:.3f} m "
            f"({model['score']} statistic, eps {model['eps']:g}){precision}"
        )
    parts.append(f"CPU {record['cpu']['model']} ({record['cpu']['isa']})")
    packages = ", ".join(
        f"{k} {v}" for k, v in record["versions"].items() if k in ("onnxruntime", "mujoco", "torch")
    )
    parts.append(packages)
    if "episodes" in record:
        parts.append(f"{record['episodes']:,} episodes")
    return "Made by " + "; ".join(parts) + f". Files: `docs/results/{name}/`."


WTW_NOTE = (
    "Each row pools the low-level policies ({policies}) and the difficulties; n counts episodes (one "
    "scene x controller x filter each); rates with 95 % Wilson intervals; v_bar, r_bar and q_bar over "
    "the successful episodes. The paper's rows are for its WTW walking policy (PS + WTW, NVE + WTW)."
)
ABS_NOTE = (
    "Each row pools the difficulties (one scene x filter an episode, n episodes); rates with 95 % Wilson "
    "intervals; v_bar, r_bar and q_bar over the successful episodes. The paper's column is its Table III "
    "(the hard difficulty's appendix row)."
)


def table_iii(
    cells: list[dict[str, Any]], planners: tuple[str, ...] = GOAL_PLANNERS, note: str = WTW_NOTE
) -> list[str]:
    """Table III: per goal-seeking planner and filter, over every policy and difficulty, beside the
    paper's row where it has one; ``note`` under it (``{policies}`` names the pooled policies)."""
    cells = [c for c in cells if c["planner"] in planners]
    paper = _read_json(RESULTS / "paper.json")["table_iii"]
    lines = [
        "| controller | filter | n | success | collision | timeout | v_bar (m/s) | r_bar | q_bar (m) "
        "| paper: success / collision |",
        "| --- " * 10 + "|",
    ]
    for planner in planners:
        for name_ in _filters(cells):
            group = [c for c in cells if c["planner"] == planner and c["filter"] == name_]
            if not group:
                continue
            t = pooled(group)
            reference = paper.get(PAPER_CONTROLLERS.get(planner, planner), {}).get(
                PAPER_FILTERS.get(name_, "")
            )
            ref = "-" if reference is None else f"{reference['success']:.2f} / {reference['collision']:.2f}"
            lines.append(
                f"| {PAPER_CONTROLLERS.get(planner, planner)} | {FILTER_NAMES[name_]} | {t['trials']} | "
                f"{rate(t['success'], t['trials'])} | "
                f"{rate(t['collision'], t['trials'])} | {rate(t['timeout'], t['trials'])} | "
                f"{_number(t['v_bar'])} | {_number(t['r_bar'])} | {_number(t['q_bar'])} | {ref} |"
            )
    policies = sorted({c["policy"] for c in cells})
    return [*lines, "", note.format(policies=", ".join(policies))]


def abs_difficulties(cells: list[dict[str, Any]]) -> list[str]:
    """The first block per difficulty: each filter's success and collision."""
    difficulties = [d for d in ("easy", "medium", "hard") if any(c["difficulty"] == d for c in cells)]
    lines = [
        "| filter | " + " | ".join(f"{d}: success / collision" for d in difficulties) + " |",
        "| --- " * (1 + len(difficulties)) + "|",
    ]
    for name_ in _filters(cells):
        row = []
        for difficulty in difficulties:
            t = pooled([c for c in cells if (c["filter"], c["difficulty"]) == (name_, difficulty)])
            row.append(f"{rate(t['success'], t['trials'])} / {rate(t['collision'], t['trials'])}")
        lines.append(f"| {FILTER_NAMES[name_]} | " + " | ".join(row) + " |")
    n = {c["trials"] for c in cells}
    return [*lines, "", f"{'/'.join(map(str, sorted(n)))} episodes a cell; rates with 95 % Wilson intervals."]


def grid_table(cells: list[dict[str, Any]]) -> list[str]:
    """Fig. 5's grid in numbers: per filter, the safety rate (no collision) over every cell, at
    the lowest friction, and in its worst cell."""
    from sim.benchmark.conditions import GRID_CELLS, GRID_FRICTIONS

    lines = [
        "| filter | n | safe, every cell | safe at friction 0.5 | worst cell: safe | success, every cell |",
        "| --- " * 6 + "|",
    ]
    for name_ in _filters(cells):
        mine = [c for c in cells if c["filter"] == name_]
        t = pooled(mine)
        slippery = pooled([c for c in mine if GRID_CELLS[c["difficulty"]][1] == GRID_FRICTIONS[0]])
        worst = min(mine, key=lambda c: (1 - c["collision"] / c["trials"], c["difficulty"]))
        payload, friction = GRID_CELLS[worst["difficulty"]]
        lines.append(
            f"| {FILTER_NAMES[name_]} | {t['trials']} | {rate(t['trials'] - t['collision'], t['trials'])} | "
            f"{rate(slippery['trials'] - slippery['collision'], slippery['trials'])} | "
            f"{rate(worst['trials'] - worst['collision'], worst['trials'])} "
            f"at {payload:+.1f} kg, mu {friction:g} | "
            f"{rate(t['success'], t['trials'])} |"
        )
    lines += [
        "",
        "Safe: the episode ended without a collision (a success or a timeout); n counts episodes (one "
        "scene x filter each, every cell's scenes Table III's medium ones at the cell's payload and "
        "friction); rates with 95 % Wilson intervals. `docs/figures/abs_safety_grid.png` draws every cell.",
    ]
    return lines


def abs_threshold_table() -> list[str]:
    """The ABS switch's threshold on the selection scenes: per threshold (one collected folder
    each, ``abs/threshold/threshold-<m>``), ABS-Agile with and without the filter."""
    threshold = lambda folder: folder.name.removeprefix("threshold-")  # noqa: E731
    folders = sorted((RESULTS / "abs" / "threshold").glob("threshold-*"), key=lambda p: float(threshold(p)))
    lines = [
        "| threshold (m) | n | success | collision | r_bar | v_bar (m/s) |",
        "| --- " * 6 + "|",
    ]
    for folder in folders:
        cells = read_cells(folder / "cells.csv")
        for name_, label in (("none", "no filter"), ("abs", threshold(folder))):
            if name_ == "none" and folder != folders[0]:
                continue  # the same episodes in every folder
            t = pooled([c for c in cells if c["filter"] == name_])
            lines.append(
                f"| {label} | {t['trials']} | {rate(t['success'], t['trials'])} | "
                f"{rate(t['collision'], t['trials'])} | {_number(t['r_bar'])} | {_number(t['v_bar'])} |"
            )
    settings = _read_json(folders[0] / "settings.json")
    lines += [
        "",
        f"ABS-Agile on Table III's three difficulties under seed {settings['seed']}, from the scene "
        "index the command's `benchmark.first_trial` names on: no stage trained on them and the "
        "benchmark's table never draws them (its seed is 0). n counts episodes; rates with 95 % Wilson "
        "intervals; r_bar and v_bar over the successful episodes.",
        "",
        provenance_line(str(folders[0].relative_to(RESULTS))),
    ]
    return lines


def plot_safety_grid(cells: list[dict[str, Any]], path: Path) -> None:
    """Fig. 5: per filter, the safety rate of each (payload, friction) cell as a heat map."""
    import numpy as np
    from matplotlib.figure import Figure

    from sim.benchmark.conditions import GRID_CELLS, GRID_FRICTIONS, GRID_PAYLOADS

    filters = _filters(cells)
    fig = Figure(figsize=(3.0 * len(filters) + 1.0, 3.3), layout="constrained")
    axes = fig.subplots(1, len(filters), sharey=True, squeeze=False)[0]
    for ax, name_ in zip(axes, filters, strict=True):
        safe = np.full((len(GRID_PAYLOADS), len(GRID_FRICTIONS)), np.nan)
        for c in cells:
            if c["filter"] == name_:
                payload, friction = GRID_CELLS[c["difficulty"]]
                safe[GRID_PAYLOADS.index(payload), GRID_FRICTIONS.index(friction)] = (
                    1 - c["collision"] / c["trials"]
                )
        image = ax.imshow(safe, origin="lower", cmap="RdYlGn", vmin=0.5, vmax=1.0, aspect="auto")
        for (i, j), value in np.ndenumerate(safe):
            ax.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(GRID_FRICTIONS)), [f"{f:g}" for f in GRID_FRICTIONS])
        ax.set_yticks(range(len(GRID_PAYLOADS)), [f"{p:+g}" for p in GRID_PAYLOADS])
        ax.set_xlabel("friction")
        ax.set_title(f"ABS-Agile + {FILTER_NAMES[name_]}", fontsize=10)
    axes[0].set_ylabel("payload (kg)")
    fig.colorbar(image, ax=axes, shrink=0.8, label="safety rate (no collision)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def family_table(cells: list[dict[str, Any]]) -> list[str]:
    """A hand-designed family (Table IV's columns and ours): per variant, controller and filter, the
    outcome rates with their intervals, the stall fraction, v_bar, r_bar, q_bar and the fraction of
    steps whose bound was clipped to the trained range."""
    from sim.benchmark.conditions import FAMILIES

    present = {c["difficulty"] for c in cells}
    variants = [v for family in FAMILIES.values() for v in family.variants if v in present]
    outcomes = OUTCOMES if any(c["fall"] for c in cells) else OUTCOMES[:3]  # a disc never falls
    lines = [
        "| variant | controller | filter | n | "
        + " | ".join(outcomes)
        + " | stall | v_bar (m/s) | r_bar | q_bar (m) | bound clipped |",
        "| --- " * (9 + len(outcomes)) + "|",
    ]
    for variant in variants:
        for planner in GOAL_PLANNERS:
            for name_ in _filters(cells):
                group = [
                    c
                    for c in cells
                    if (c["difficulty"], c["planner"], c["filter"]) == (variant, planner, name_)
                ]
                if not group:
                    continue
                t, n = pooled(group), sum(c["trials"] for c in group)
                lines.append(
                    f"| {variant} | {planner}/{group[0]['policy']} | {FILTER_NAMES[name_]} | {n} | "
                    + " | ".join(rate(t[o], n) for o in outcomes)
                    + f" | {_number(t['stall'])} | {_number(t['v_bar'])} | {_number(t['r_bar'])} | "
                    f"{_number(t['q_bar'])} | {_number(t['clipped'], 3)} |"
                )
    lines += [
        "",
        "n counts episodes (one scene x controller x filter each); rates with 95 % Wilson intervals; "
        "v_bar, r_bar and q_bar over the successful episodes; stall and bound clipped over every episode"
        + ("." if len(outcomes) == 4 else "; no episode fell."),
    ]
    return lines


def corridor_settings_table(runs: tuple[str, ...]) -> list[str]:
    """The front cone and the uncalibrated output, each on and off, in the maze's and the indoor
    families' variants: success and collision pooled over the goal seekers, with intervals."""
    lines = [
        "| robot | variant | n | " + " | ".join(FILTER_NAMES[f] for f in CORRIDOR_SETTINGS) + " |",
        "| --- " * (3 + len(CORRIDOR_SETTINGS)) + "|",
    ]
    for run in runs:
        cells = read_cells(RESULTS / "families" / run / "cells.csv")
        for variant in dict.fromkeys(c["difficulty"] for c in cells):
            entries, n = [], 0
            for name_ in CORRIDOR_SETTINGS:
                group = [c for c in cells if (c["difficulty"], c["filter"]) == (variant, name_)]
                if not group:
                    entries.append("-")
                    continue
                t = pooled(group)
                n = t["trials"]
                entries.append(f"{rate(t['success'], n)} / {rate(t['collision'], n)}")
            lines.append(f"| {run.rpartition('-')[2]} | {variant} | {n} | " + " | ".join(entries) + " |")
    lines += [
        "",
        "Each cell is success / collision over PS and NVE together (n episodes a cell), with 95 % "
        "Wilson intervals; - where that filter did not run.",
    ]
    return lines


def operator_table(cells: list[dict[str, Any]]) -> list[str]:
    """The operator (HMN, no goal) per filter: collision rate, time to the first intervention and
    the mean deviation from the nominal twist while the filter is active."""
    cells = [c for c in cells if c["planner"] in OPERATOR_PLANNERS]
    lines = [
        "| filter | n | collision | first intervention (s) | mean ‖u - u_nom‖ when active |",
        "| --- " * 5 + "|",
    ]
    for name_ in _filters(cells):
        t = pooled([c for c in cells if c["filter"] == name_])
        lines.append(
            f"| {FILTER_NAMES[name_]} | {t['trials']} | {rate(t['collision'], t['trials'])} | "
            f"{_number(t['first_intervention'])} | {_number(t['deviation'])} |"
        )
    lines += ["", "Pooled over the policies and difficulties; n counts episodes."]
    return lines


def go1_table(cells: list[dict[str, Any]]) -> list[str]:
    """The Go1: per trot and filter, each planner's outcome counts and the collision rate."""
    planners = [p for p in (*GOAL_PLANNERS, *OPERATOR_PLANNERS) if any(c["planner"] == p for c in cells)]
    lines = [
        "| trot | filter | " + " | ".join(planners) + " | goal seekers' collision |",
        "| --- " * (3 + len(planners)) + "|",
    ]
    for policy in sorted({c["policy"] for c in cells}):
        for name_ in _filters(cells):
            row = [c for c in cells if c["policy"] == policy and c["filter"] == name_]
            if not row:
                continue
            entries = []
            for planner in planners:
                t = pooled([c for c in row if c["planner"] == planner])
                if planner in GOAL_PLANNERS:
                    entries.append(
                        f"{t['success']} / {t['collision']} / {t['timeout']} / {t['fall']} of {t['trials']}"
                    )
                else:
                    entries.append(f"{t['collision']} / {t['fall']} of {t['trials']}")
            seekers = pooled([c for c in row if c["planner"] in GOAL_PLANNERS])
            lines.append(
                f"| `{policy}` | {FILTER_NAMES[name_]} | "
                + " | ".join(entries)
                + f" | {rate(seekers['collision'], seekers['trials'])} |"
            )
    lines += [
        "",
        "Goal seekers' cells are success / collision / timeout / fall counts, the operator's (HMN) "
        "collision / fall; n counts episodes, pooled over the difficulties; the collision rate with its "
        "95 % Wilson interval.",
    ]
    return lines


def _limit_label(settings: dict[str, Any]) -> str:
    limit = settings.get("speed_limit")
    return "whole box" if limit is None else f"{limit['share']:g} x nominal, floor {limit['floor']:g} m/s"


def speed_limit_table(robot: str, runs: tuple[str, ...] = ("off", "on")) -> list[str]:
    """OCR under each speed-limit setting (``docs/results/speed-limit/<robot>-<run>``), per controller:
    its outcome rates, v_bar and the fraction of active steps faster than asked."""
    folder = RESULTS / "speed-limit"
    settings = {run: _read_json(folder / f"{robot}-{run}" / "settings.json") for run in runs}
    cells = {
        run: [c for c in read_cells(folder / f"{robot}-{run}" / "cells.csv") if c["filter"] == "ocr"]
        for run in runs
    }
    lines = [
        "| controller | QP's forward speed | n | success | collision | v_bar (m/s) | faster than asked "
        "| excess (m/s) |",
        "| --- " * 8 + "|",
    ]
    for planner in (*GOAL_PLANNERS, *OPERATOR_PLANNERS):
        for policy in sorted({c["policy"] for run in runs for c in cells[run]}):
            for run in runs:
                t = pooled([c for c in cells[run] if (c["planner"], c["policy"]) == (planner, policy)])
                if not t["trials"]:
                    continue
                goal = planner in GOAL_PLANNERS
                success = rate(t["success"], t["trials"]) if goal else "-"
                lines.append(
                    f"| {planner}/{policy} | {_limit_label(settings[run])} | {t['trials']} | "
                    f"{success} | {rate(t['collision'], t['trials'])} | "
                    f"{_number(t['v_bar']) if goal else '-'} | {_number(t['overspeed'], 3)} | "
                    f"{_number(t['excess_speed'])} |"
                )
    lines += [
        "",
        "OCR, the deployed filter, on the same scenes under each setting of the QP's upper forward speed: "
        "the whole box (eq. 16 as published) or at most the nominal's, never under the floor. n counts "
        "episodes, pooled over the difficulties; rates with 95 % Wilson intervals; v_bar over the "
        "successful episodes; faster than asked: the share of the active steps whose forward speed exceeds "
        "the nominal's by more than 1 mm/s (the floor allows up to its speed), averaged over the episodes; "
        "excess: the most an episode's forward speed exceeded the nominal's, averaged over the episodes. "
        "HMN has no goal: collisions only.",
    ]
    for run in runs:
        lines += ["", provenance_line(f"speed-limit/{robot}-{run}")]
    return lines


def speed_limit_filters() -> list[str]:
    """Every filter that runs the QP, pooled per controller: Table III's rates (``docs/results/disc``)
    beside those with the speed limit (``docs/results/speed-limit/disc-all-on``)."""
    off, on = (
        read_cells(RESULTS / "disc" / "cells.csv"),
        read_cells(RESULTS / "speed-limit" / "disc-all-on" / "cells.csv"),
    )
    lines = ["| controller | filter | n | success: off | on | collision: off | on |", "| --- " * 7 + "|"]
    for planner in (*GOAL_PLANNERS, *OPERATOR_PLANNERS):
        for name_ in ("ocr", "ocr_no_de", "ocr_no_cal", "oracle", "oracle_fixed"):
            a, b = (
                pooled([c for c in cells if (c["planner"], c["filter"]) == (planner, name_)])
                for cells in (off, on)
            )
            if not a["trials"] or not b["trials"]:
                continue
            success = (
                f"{rate(a['success'], a['trials'])} | {rate(b['success'], b['trials'])}"
                if planner in GOAL_PLANNERS
                else "- | -"
            )
            lines.append(
                f"| {planner} | {FILTER_NAMES[name_]} | {b['trials']} | {success} | "
                f"{rate(a['collision'], a['trials'])} | {rate(b['collision'], b['trials'])} |"
            )
    lines += [
        "",
        "Pooled over the policies and difficulties; n counts episodes; rates with 95 % Wilson intervals. "
        "Off: Table III (`docs/results/disc/`), on: the same benchmark with the speed limit.",
        "",
        provenance_line("speed-limit/disc-all-on"),
    ]
    return lines


def _counts(t: dict[str, Any], goal: bool) -> str:
    """``success / collision / timeout`` of pooled cells (collisions alone for an operator)."""
    return f"{t['success']} / {t['collision']} / {t['timeout']}" if goal else f"{t['collision']}"


def lead_sweep() -> list[str]:
    """OCR on ``smooth`` at each lead of the sweep (``docs/results/lead-sweep/lead_<s>``), per planner."""
    folders = sorted((RESULTS / "lead-sweep").glob("lead_*"), key=lambda f: float(f.name[len("lead_") :]))
    if not folders:
        raise ResultsError(
            f"no lead_* folder under {RESULTS / 'lead-sweep'}: collect the sweep's folders first"
        )
    lines = [
        "| lead (s) | PS: success / collision / timeout | NVE | HMN: collisions | HMN collision rate |",
        "| --- " * 5 + "|",
    ]
    for folder in folders:
        cells = read_cells(folder / "cells.csv")
        lead = _read_json(folder / "settings.json")["filter_settings"]["lead"]
        by = {
            p: pooled([c for c in cells if c["planner"] == p]) for p in (*GOAL_PLANNERS, *OPERATOR_PLANNERS)
        }
        hmn = by["HMN"]
        lines.append(
            f"| {lead:g} | {_counts(by['PS'], True)} | {_counts(by['NVE'], True)} | {_counts(hmn, False)} | "
            f"{rate(hmn['collision'], hmn['trials'])} |"
        )
    lines += [
        "",
        "OCR on the disc's `smooth` tracker, scenes 0-39 of each difficulty (the scenes the lead was "
        f"chosen on), {by['PS']['trials']} episodes per planner and lead, pooled over the difficulties; "
        "the HMN rate with its 95 % Wilson interval.",
    ]
    for folder in folders:
        lines += ["", provenance_line(f"lead-sweep/{folder.name}")]
    return lines


def cbf_lead(robot: str) -> list[str]:
    """The CBF without the lead (``docs/results/cbf-lead/<robot>-before``) and with it (the
    current table, ``docs/results/<robot>``), per controller."""
    before = read_cells(RESULTS / "cbf-lead" / f"{robot}-before" / "cells.csv")
    after = [c for c in read_cells(RESULTS / robot / "cells.csv") if c["filter"] == "cbf"]
    profiles = _read_json(RESULTS / robot / "settings.json").get("profiles", {})
    lines = [
        "| controller | lead (s) | n | success: without | with | collision: without | with |",
        "| --- " * 7 + "|",
    ]
    for planner in (*GOAL_PLANNERS, *OPERATOR_PLANNERS):
        for policy in sorted({c["policy"] for c in after}):
            a, b = (
                pooled([c for c in cells if (c["planner"], c["policy"]) == (planner, policy)])
                for cells in (before, after)
            )
            if not a["trials"] or not b["trials"]:
                continue
            goal = planner in GOAL_PLANNERS
            success = (
                f"{rate(a['success'], a['trials'])} | {rate(b['success'], b['trials'])}" if goal else "- | -"
            )
            lines.append(
                f"| {planner}/{policy} | {profiles.get(policy, {}).get('lead', 0):g} | {b['trials']} | "
                f"{success} | {rate(a['collision'], a['trials'])} | {rate(b['collision'], b['trials'])} |"
            )
    lines += [
        "",
        "The CBF on the same scenes, reading its barrier at the scan's origin (without) and at the pose "
        "the policy's lead predicts (with); n counts episodes, pooled over the difficulties; rates with "
        "95 % Wilson intervals; HMN has no goal: collisions only. A policy with no lead runs the same "
        "barrier both ways.",
        "",
        provenance_line(f"cbf-lead/{robot}-before"),
        "",
        provenance_line(robot),
    ]
    return lines


def models_table(name: str) -> list[str]:
    """One row per controller x filter (x trot) of ``docs/results/<name>/models.csv``: each model's
    success and collision rates, then every model's with the crossed bootstrap's interval."""
    from sim.benchmark.models import EVERY

    facts = _read_json(RESULTS / name / "models.json")
    group, models = facts["group"], [m["name"] for m in facts["models"]]
    with open(RESULTS / name / "models.csv", newline="") as f:
        lines = list(csv.DictReader(f))
    rows: dict[tuple, dict[str, dict[str, str]]] = {}
    for line in lines:
        rows.setdefault(tuple(line[g] for g in group), {})[line["model"]] = line
    labels = {
        "planner": "controller",
        "policy": "trot",
        "filter": "filter",
        "delta": "delta",
        "difficulty": "difficulty",
    }
    header = [labels[g] for g in group] + [f"{m}: success / collision" for m in models]
    header += ["every model: n", "success", "collision"]
    out = ["| " + " | ".join(header) + " |", "| --- " * len(header) + "|"]
    for key, by_model in rows.items():
        cells = [FILTER_NAMES.get(k, k) if g == "filter" else k for g, k in zip(group, key, strict=True)]
        operator = "planner" in group and key[group.index("planner")] in OPERATOR_PLANNERS
        for model in models:
            m = by_model[model]
            n = int(m["episodes"])
            success = "-" if operator else f"{int(m['success']) / n:.3f}"
            cells.append(f"{success} / {int(m['collision']) / n:.3f}")
        every = by_model[EVERY]
        n = int(every["episodes"])
        cells.append(str(n))
        for outcome in ("success", "collision"):
            lo, hi = float(every[f"{outcome}_lo"]), float(every[f"{outcome}_hi"])
            shown = operator and outcome == "success"
            cells.append("-" if shown else f"{int(every[outcome]) / n:.3f} [{lo:.3f}, {hi:.3f}]")
        out.append("| " + " | ".join(cells) + " |")
    levels = ", ".join(
        f"{m['name']} (`{m['sha256'][:12]}`) {m['delta']:.3f} m / {_number(m['near_boundary_mae'], 3)} m"
        + ("" if m.get("val_loss") is None else f", val/loss {m['val_loss']:.4f}")
        for m in facts["models"]
    )
    episodes = int(next(iter(rows.values()))[models[0]]["episodes"])
    out += [
        "",
        f"Each model ran the same {episodes} episodes per row (an episode: one scene under one controller, "
        "low-level policy and filter); "
        "the operator (HMN) has no goal, so only its collisions count. "
        "A model's column gives its rates; the last two give every model's episodes together, with a 95 % "
        f"interval from {facts['reps']} crossed-bootstrap resamples of the models and, within each "
        "difficulty, of the scenes: it counts the training run as a random factor (widened where the pooled "
        "episodes' Wilson interval is wider; a bootstrap of no events gives [0, 0]). Each model "
        f"(sha256), its deployed delta / near-boundary MAE: {levels}.",
        "",
        provenance_line(name),
    ]
    return out


def render_bag_report() -> str:
    """The figures of ``python -m ocr_node.bag`` on the example drive (``docs/results/bag``), with how
    the drive and its bag were made."""
    folder = RESULTS / "bag"
    drive = _read_json(folder / "drive.json")
    report = (folder / "report.md").read_text().splitlines()
    body = [line for line in report if line.startswith("|") or (line and not line.startswith(("#", "!")))]
    facts = drive["drive"]
    lidar = drive["lidar"]
    return "\n".join(
        [
            *body,
            "",
            f"The drive: {facts['planner']} with no filter on the {facts['scene']} benchmark scene "
            f"({facts['outcome']} after {facts['duration_s']:.1f} s), its scans ray-cast from a "
            f"{lidar['rays']}-ray LiDAR over {math.degrees(lidar['field_rad']):.0f} degrees mounted "
            f"{lidar['offset'][0]:g} m ahead of the centre. Made by `{drive['command']}` at commit "
            f"`{_short(drive['code']['commit'] or '-')}`, model sha256 `{drive['model']['sha256'][:12]}`, "
            f"delta {drive['model']['delta']:.3f} m. Files: `docs/results/bag/`.",
        ]
    )


def rendered(table: Callable[[list[dict[str, Any]]], list[str]], name: str) -> Callable[[], str]:
    """A block's renderer: ``table`` of ``docs/results/<name>/cells.csv`` and its provenance line."""

    def render() -> str:
        lines = table(read_cells(RESULTS / name / "cells.csv"))
        return "\n".join([*lines, "", provenance_line(name)])

    return render


def _levels(calibration: dict[str, Any], statistic: str) -> dict[float, dict[str, Any]]:
    entry = calibration["statistics"].get(statistic)
    return {} if entry is None else {float(row["eps"]): row for row in entry["levels"]}


def _interval(row: dict[str, Any]) -> str:
    interval = row.get("interval")
    if not interval or any(v is None for v in interval):
        return ""
    return f" [{interval[0]:.2f}, {interval[1]:.2f}]"


def render_table_ii() -> str:
    """Table II: delta per eps, the deployed statistic's and the paper statistic's, beside the paper."""
    calibration = _read_json(RESULTS / "calibration" / "calibration.json")
    paper = _read_json(RESULTS / "paper.json")["table_ii"]
    deployed = calibration["deployed"]
    statistics = [deployed["score"]] + (["paper"] if deployed["score"] != "paper" else [])
    eps = sorted({float(e) for e in paper["delta"]}, reverse=True)
    lines = [
        "| eps | "
        + " | ".join(f"delta, {s} statistic (m)" for s in statistics)
        + " | paper's Table II (m) |",
        "| --- " * (2 + len(statistics)) + "|",
    ]
    for e in eps:
        cells = []
        for statistic in statistics:
            row = _levels(calibration, statistic).get(e)
            cells.append(
                "-" if row is None or row["delta"] is None else f"{row['delta']:.2f}{_interval(row)}"
            )
        lines.append(f"| {e:g} | " + " | ".join(cells) + f" | {paper['delta'][f'{e:g}']:.2f} |")
    lines += [
        "",
        f"Deployed: delta {deployed['delta']:.3f} m, the {deployed['score']} statistic at eps "
        f"{deployed['eps']:g}, on N = {deployed['num_points']:,} points; "
        f"{calibration['bootstrap']['delta_coverage']:.0%} bootstrap intervals (resampling the calibration "
        f"environments) in brackets. The paper's levels come from N = {paper['N']:.0e} points and "
        f"beta = {paper['beta']:g}; "
        f"ours from beta = {calibration['beta']:g}.",
        "",
        provenance_line("calibration"),
    ]
    return "\n".join(lines)


def render_calibration() -> str:
    """Every statistic's level per eps with its interval, N and its check on the test split, then the
    network's accuracy figures."""
    calibration = _read_json(RESULTS / "calibration" / "calibration.json")
    deployed = calibration["deployed"]
    lines = [
        "| statistic | eps | N | delta (m) | bootstrap interval (m) | test split: event rate |",
        "| --- " * 6 + "|",
    ]
    for statistic, entry in calibration["statistics"].items():
        for row in entry["levels"]:
            delta = "-" if row["delta"] is None else f"{row['delta']:.3f}"
            interval = _interval(row).strip(" []") or "-"
            check = row.get("held_out")
            event = "-" if not check else f"{check['rate']:.4f} [{check['lo']:.4f}, {check['hi']:.4f}]"
            chosen = statistic == deployed["score"] and float(row["eps"]) == float(deployed["eps"])
            label = f"**{statistic}** (deployed)" if chosen else statistic
            lines.append(
                f"| {label} | {row['eps']:g} | {row['num_points']:,} | {delta} | {interval} | {event} |"
            )
    lines += [
        "",
        "N counts calibration points, each drawn independently (its own environment, origin and state; "
        "the conditional statistic keeps the unsafe ones). The bootstrap interval of delta resamples the "
        f"calibration environments ({calibration['bootstrap']['delta_coverage']:.0%} coverage). The test "
        "split's rate is the share of its points, from environments no stage fitted or selected on, where "
        "the event that the level bounds happens; its 95 % interval resamples the test environments.",
        "",
    ]
    if calibration.get("near_boundary_mae") is not None:
        lines.append(f"- near-boundary mean absolute error: {calibration['near_boundary_mae']:.3f} m")
    if calibration.get("unsafe_predicted_safe") is not None:
        lines.append(
            f"- unsafe calibration points the network calls safe: {calibration['unsafe_predicted_safe']:.4f}"
        )
    row = _levels(calibration, deployed["score"]).get(float(deployed["eps"]))
    if row and row.get("held_out"):
        lines.append(_held_out_line(row["held_out"]))
    lines += ["", provenance_line("calibration")]
    return "\n".join(lines)


def _held_out_line(check: dict[str, Any]) -> str:
    return (
        f"- test split (environments no stage fitted or selected on): the deployed level's event in "
        f"{check['events']} of {check['points']:,} points, rate {check['rate']:.4f} "
        f"[{check['lo']:.4f}, {check['hi']:.4f}] (95 %, resampling the test environments), in "
        f"{check['environments_with_events']} of {check['environments']} environments"
    )


def _train_lines() -> list[str]:
    path = RESULTS / "train" / "output.txt"
    if not path.is_file():
        raise ResultsError(f"no result file {_shown(path)}; run `python {_script()} collect-train`")
    return path.read_text().splitlines()


def render_train_output() -> str:
    """Every summary line of ``make train``: metrics, each calibration level, the export's checks."""
    lines = "\n".join(_train_lines())
    return "```console\n$ make train\n...\n" + lines + "\n```\n\n" + provenance_line("train")


def render_train_tail() -> str:
    """The lines of ``make train`` a user reads first: fit, the deployed level, the file written."""
    keep = ("val/", "best checkpoint", "deployed delta", "test split", "wrote ", "deployable")
    lines = "\n".join(line for line in _train_lines() if line.startswith(keep))
    return "```console\n$ make train\n...\n" + lines + "\n```\n\n" + provenance_line("train")


def _duration(seconds: float) -> str:
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s" if minutes else f"{rest} s"


def render_train_timings() -> str:
    """``make train`` and ``make test`` wall time per CPU class, from ``timings.csv``."""
    path = RESULTS / "timings.csv"
    if not path.is_file():
        raise ResultsError(f"no result file {_shown(path)}")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    lines = [
        "| command | CPU class | CPU | precision | wall time | commit | conditions |",
        "| --- " * 7 + "|",
    ]
    for row in rows:
        commit = f"`{row['commit'][:7]}`" if row["commit"] else "-"
        lines.append(
            f"| `{row['command']}` | {row['isa']} | {row['cpu']} | {row['precision'] or '-'} | "
            f"{_duration(float(row['seconds']))} | {commit} | {row['conditions']} |"
        )
    lines += ["", "Wall time of the whole command, from `docs/results/timings.csv`."]
    return "\n".join(lines)


def render_performance(name: str = "bench") -> str:
    """Every ``bench/`` script's printed figures in ``docs/results/<name>``, with the machine they ran on."""
    folder = RESULTS / name
    record = _read_json(folder / "provenance.json")
    out = [
        f"Measured by `{record['command']}` at commit `{_short(record['commit'])}` on "
        f"{record['cpu']['model']} "
        f"({record['cpu']['isa']}), " + ", ".join(f"{k} {v}" for k, v in record["versions"].items()) + ".",
        "",
    ]
    for name in record["scripts"]:
        text = (folder / f"{name}.txt").read_text().rstrip("\n")
        out += [f"**`bench/{name}.py`**", "", "```text", text, "```", ""]
    return "\n".join(out).rstrip("\n")


RENDERERS: dict[str, Callable[[], str]] = {
    "train-output": render_train_output,
    "train-tail": render_train_tail,
    "train-timings": render_train_timings,
    "table-ii": render_table_ii,
    "calibration": render_calibration,
    "table-iii-disc": rendered(table_iii, "disc"),
    "table-iii-disc-hmn": rendered(operator_table, "disc"),
    "go1": rendered(go1_table, "go1"),
    "speed-limit-disc": lambda: "\n".join(speed_limit_table("disc", ("off", "on", "floor"))),
    "speed-limit-go1": lambda: "\n".join(speed_limit_table("go1")),
    "speed-limit-filters": lambda: "\n".join(speed_limit_filters()),
    "lead-sweep": lambda: "\n".join(lead_sweep()),
    "cbf-lead-disc": lambda: "\n".join(cbf_lead("disc")),
    "cbf-lead-go1": lambda: "\n".join(cbf_lead("go1")),
    "performance": render_performance,
    "bag-report": render_bag_report,
    "filter-step-before": lambda: render_performance("filter-step/before"),
    "filter-step-after": lambda: render_performance("filter-step/after"),
    "movers-bench": lambda: render_performance("movers-bench"),
    "abs-bench": lambda: render_performance("abs/bench"),
    "obstacle-motion-bench": lambda: render_performance("obstacle-motion-bench"),
    "seeds-disc": lambda: "\n".join(models_table("seeds/disc")),
    "seeds-go1": lambda: "\n".join(models_table("seeds/go1")),
    "rounding": lambda: "\n".join(
        diff_table(("rounding/reference", "rounding/control", "rounding/delta-shift"))
    ),
    **{f"family-{run}": rendered(family_table, f"families/{run}") for run in FAMILY_RUNS},
    "table-iii-abs": rendered(lambda cells: table_iii(cells, ("ABS",), ABS_NOTE), "abs/disc"),
    "table-iii-abs-difficulties": rendered(abs_difficulties, "abs/disc"),
    "abs-training": render_abs_training,
    "abs-threshold": lambda: "\n".join(abs_threshold_table()),
    "abs-grid": rendered(grid_table, "abs/grid"),
    "corridor-settings": lambda: "\n".join(
        [
            *corridor_settings_table(("maze-disc", "indoor-disc", "maze-go1", "indoor-go1")),
            "",
            provenance_line("families/indoor-disc"),
        ]
    ),
    **{
        f"moving-{part}-{robot}": (lambda robot=robot, part=part: moving_block(f"moving/{robot}", part))
        for robot in ("disc", "go1")
        for part in ("people", "speed", "boxdrop", "summary")
    },
}


def print_folder(folder: Path, legged: bool) -> None:
    """Prints the tables of a benchmark folder's ``trials.csv`` (Table III and the operator's, or the
    Go1's layout) as Markdown."""
    cells = cells_of(benchmark_folder(folder)[0])
    tables = [go1_table] if legged else [table_iii, operator_table]
    print("\n\n".join("\n".join(table(cells)) for table in tables))


FIGURES = ROOT / "docs" / "figures"


def plot_overview(cells: list[dict[str, Any]], paper: dict[str, Any], path: Path) -> None:
    """The disc's Table III as one picture: per planner, success (up) and collision (down) of each
    filter with its 95 % Wilson interval, the paper's rate as a black tick where it has one."""
    from matplotlib.figure import Figure

    planners = [p for p in (*GOAL_PLANNERS, *OPERATOR_PLANNERS) if any(c["planner"] == p for c in cells)]
    filters = _filters(cells)
    fig = Figure(figsize=(3.2 * len(planners) + 1.0, 3.6), layout="constrained")
    axes = fig.subplots(1, len(planners), sharey=True, squeeze=False)[0]
    for ax, planner in zip(axes, planners, strict=True):
        for k, name in enumerate(filters):
            t = pooled([c for c in cells if c["planner"] == planner and c["filter"] == name])
            outcomes = (
                (("success", 1.0), ("collision", -1.0))
                if planner in GOAL_PLANNERS
                else (("collision", -1.0),)
            )
            for outcome, sign in outcomes:
                value = t[outcome] / t["trials"]
                lo, hi = wilson_interval(t[outcome], t["trials"])
                ax.bar(k, sign * value, 0.8, color=f"C{k}", alpha=1.0 if sign > 0 else 0.5)
                below, above = (value - lo, hi - value) if sign > 0 else (hi - value, value - lo)
                ax.errorbar(
                    k, sign * value, yerr=[[max(below, 0.0)], [max(above, 0.0)]], fmt="none", ecolor="k",
                    elinewidth=0.8, capsize=2,
                )  # fmt: skip
                reference = paper.get(planner, {}).get(PAPER_FILTERS.get(name, ""))
                if reference is not None:
                    ax.plot([k - 0.4, k + 0.4], [sign * reference[outcome]] * 2, color="k", lw=1.6)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(range(len(filters)), [FILTER_NAMES[f] for f in filters], rotation=45, ha="right")
        ax.set_title(planner if planner in GOAL_PLANNERS else f"{planner} (operator, no goal)", fontsize=10)
        ax.set_ylim(-1.05, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("success rate (up), collision rate (down)")
    fig.suptitle(
        "OCR on the disc robot: outcome rates per filter, 95 % Wilson intervals; black: the paper",
        fontsize=10,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def render_figures() -> list[Path]:
    """The pictures drawn from the result files (written by ``make results``; not compared by
    ``--check``, since a PNG's bytes vary with matplotlib's version)."""
    written = []
    disc = RESULTS / "disc" / "cells.csv"
    if disc.is_file():
        path = FIGURES / "table_iii_disc.png"
        plot_overview(read_cells(disc), _read_json(RESULTS / "paper.json")["table_iii"], path)
        written.append(path)
    if (RESULTS / "abs" / "train" / "curves.csv").is_file():
        path = FIGURES / "abs_training.png"
        plot_abs_training(RESULTS / "abs" / "train", path)
        written.append(path)
    grid = RESULTS / "abs" / "grid" / "cells.csv"
    if grid.is_file():
        path = FIGURES / "abs_safety_grid.png"
        plot_safety_grid(read_cells(grid), path)
        written.append(path)
    for robot in ("disc", "go1"):
        trials = RESULTS / "moving" / robot / "trials.csv"
        if trials.is_file():
            from sim.benchmark.moving import plot_speed
            from sim.benchmark.results import read_csv

            path = FIGURES / f"moving_speed_{robot}.png"
            plot_speed(read_csv([trials]), path)
            written.append(path)
    return written


def render_text(text: str, source: str = "<text>") -> str:
    """``text`` with every marked block filled by its renderer."""

    def fill(match: re.Match) -> str:
        name = match.group("name")
        if name not in RENDERERS:
            raise ResultsError(f"{source}: unknown results block {name!r}; known: {sorted(RENDERERS)}")
        return f"{match.group(1)}\n{RENDERERS[name]()}\n\n{match.group(4)}"

    return BLOCK.sub(fill, text)


def pages() -> list[Path]:
    found = [ROOT / "README.md"]
    found += sorted(
        p for p in (ROOT / "docs").rglob("*.md") if "_build" not in p.parts and "results" not in p.parts
    )
    return [p for p in found if p.is_file()]


def render_all(check: bool) -> int:
    """Renders every page's blocks; with ``check``, writes nothing and returns 1 when any is stale."""
    stale = 0
    for page in pages():
        before = page.read_text()
        after = render_text(before, str(page.relative_to(ROOT)))
        if before == after:
            continue
        if check:
            stale += 1
            name = str(page.relative_to(ROOT))
            sys.stdout.writelines(difflib.unified_diff(
                before.splitlines(True), after.splitlines(True), f"{name} (committed)", f"{name} (rendered)"
            ))  # fmt: skip
        else:
            atomic_write_text(page, after)
            print(f"rendered {page.relative_to(ROOT)}")
    if stale:
        print(f"\n{stale} page(s) have stale result blocks; `make results` renders them.")
    if not check:
        for path in render_figures():
            print(f"drew {path.relative_to(ROOT)}")
    return 1 if stale else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare only; exit 1 with a diff if stale")
    commands = parser.add_subparsers(dest="collect")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--command", required=True, help="the command that made the files, as a user types it"
    )
    common.add_argument("--commit", help="the commit the run was made at (default: HEAD)")
    common.add_argument("--onnx", type=Path, default=ROOT / "artifacts" / "export" / "ocr_vn.onnx")
    bench = commands.add_parser("collect-benchmark", parents=[common], help="a sim.benchmark folder")
    bench.add_argument("name", help="the results folder: disc, go1, speed-limit/disc-on, ...")
    bench.add_argument("folder", type=Path)
    calibration = commands.add_parser("collect-calibration", parents=[common], help="a calibration folder")
    calibration.add_argument("folder", type=Path)
    train = commands.add_parser("collect-train", parents=[common], help="a make train log")
    train.add_argument("log", type=Path)
    train.add_argument("--seconds", type=float, help="the command's wall time")
    show = commands.add_parser("print", help="the tables of any benchmark folder, without collecting it")
    show.add_argument("folder", type=Path)
    show.add_argument("--legged", action="store_true", help="the Go1's layout: one row per trot and filter")
    models = commands.add_parser("collect-models", parents=[common], help="a sim.benchmark.models folder")
    models.add_argument("name", help="the results folder: seeds/disc, seeds/go1, ...")
    models.add_argument("folder", type=Path)
    diff = commands.add_parser(
        "collect-diff", parents=[common], help="two benchmark folders, episode by episode"
    )
    diff.add_argument("name", help="the results folder: rounding/delta-shift, ...")
    diff.add_argument("base", type=Path)
    diff.add_argument("other", type=Path)
    diff.add_argument("--what", required=True, help="what the two folders differ in, as the table says it")
    diff.add_argument("--filters", help="comma-separated filters to compare (default: every one)")
    moving_log = commands.add_parser("collect-moving", parents=[common], help="a moving-obstacle benchmark")
    moving_log.add_argument("name", help="the results folder: moving/disc or moving/go1")
    moving_log.add_argument("folder", type=Path)
    abs_train = commands.add_parser("collect-abs-train", parents=[common], help="a trained ABS folder")
    abs_train.add_argument("folder", type=Path)
    abs_train.add_argument("--seconds", type=float, help="the command's wall time")
    bench_log = commands.add_parser("collect-bench", parents=[common], help="a make bench log")
    bench_log.add_argument("log", type=Path)
    bench_log.add_argument(
        "--name", default="bench", help="the folder under docs/results (bench: the performance page's)"
    )
    args = parser.parse_args(argv)
    try:
        if args.collect == "collect-benchmark":
            print(f"wrote {collect_benchmark(args.name, args.folder, args.command, args.commit)}")
        elif args.collect == "collect-calibration":
            print(f"wrote {collect_calibration(args.folder, args.command, args.commit, args.onnx)}")
        elif args.collect == "collect-train":
            print(f"wrote {collect_train(args.log, args.command, args.commit, args.onnx, args.seconds)}")
        elif args.collect == "collect-models":
            print(f"wrote {collect_models(args.name, args.folder, args.command, args.commit)}")
        elif args.collect == "collect-diff":
            filters = args.filters.split(",") if args.filters else None
            out = collect_diff(
                args.name, args.base, args.other, filters, args.what, args.command, args.commit
            )
            print(f"wrote {out}")
        elif args.collect == "print":
            print_folder(args.folder, args.legged)
        elif args.collect == "collect-moving":
            print(f"wrote {collect_moving(args.name, args.folder, args.command, args.commit)}")
        elif args.collect == "collect-abs-train":
            print(f"wrote {collect_abs_train(args.folder, args.command, args.commit, args.seconds)}")
        elif args.collect == "collect-bench":
            print(f"wrote {collect_bench(args.log, args.command, args.commit, args.onnx, args.name)}")
        else:
            return render_all(args.check)
    except ResultsError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
