"""``python -m sim.benchmark``: the paper's Table III in MuJoCo (paper section VI; SPEC section 10).

Trials run over difficulty (Table V) x controller (planner + low-level policy) x filter. Trial i
of a difficulty is one scene (obstacles, payload, friction), a pure function of (seed,
difficulty, i), shared by every controller and filter, so differences between cells are the
filters' and not the draws'. Work is split by scene: one task runs every controller and filter
on its scene and writes ``trials/<difficulty>_<i>.csv`` atomically, so a rerun completes the
missing scenes and never duplicates one. The aggregation reads every scene file in the folder
and writes ``trials.csv``, ``summary.csv``, ``report.md`` and the figures, so the jobs of a
Hydra multirun (``-m hydra/launcher=joblib benchmark.difficulties=[easy],[medium],[hard]``)
fill and report one table.
"""

from __future__ import annotations

import csv
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from joblib import Parallel, delayed
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from ocr_vn.utils import wilson_interval
from sim.episode import EpisodeSpec, run_episode
from sim.filters import FILTERS
from sim.planners import PLANNERS
from sim.robot import TRACKERS
from sim.scene import sample_obstacles

log = logging.getLogger(__name__)
# paper Table V: payload (kg) and friction ranges, each a union of intervals
DIFFICULTIES: dict[str, dict[str, list[tuple[float, float]]]] = {
    "easy": {"payload": [(0.0, 0.0)], "friction": [(1.0, 1.0)]},
    "medium": {"payload": [(-1.0, 1.0)], "friction": [(0.5, 1.5)]},
    "hard": {"payload": [(-1.0, -0.5), (0.5, 1.0)], "friction": [(0.5, 0.75), (1.25, 1.5)]},
}
FIELDS = ("difficulty", "trial", "planner", "policy", "filter", "outcome", "duration",
          "v_bar", "r_bar", "q_bar", "payload", "friction")  # fmt: skip
OUTCOMES = ("success", "collision", "timeout")


@dataclass(frozen=True)
class Condition:
    """One trial's scene: obstacles (n, 3), payload (kg) and friction."""

    obstacles: np.ndarray
    payload: float
    friction: float


def _draw(rng: np.random.Generator, intervals: list[tuple[float, float]]) -> float:
    lo, hi = intervals[int(rng.integers(len(intervals)))]
    return float(rng.uniform(lo, hi))


def trial_condition(seed: int, difficulty: str, trial: int) -> Condition:
    """The scene of trial ``trial`` of ``difficulty``: the same for every controller and filter."""
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty {difficulty!r} not found; available: {sorted(DIFFICULTIES)}")
    rng = np.random.default_rng([seed, list(DIFFICULTIES).index(difficulty), trial])
    ranges = DIFFICULTIES[difficulty]
    return Condition(sample_obstacles(rng), _draw(rng, ranges["payload"]), _draw(rng, ranges["friction"]))


def run_scene(settings: dict[str, Any], difficulty: str, trial: int, path: str) -> str:
    """Every controller and filter on one scene; writes its rows to ``path`` atomically."""
    condition = trial_condition(settings["seed"], difficulty, trial)
    value_function = None
    if any(f.startswith("ocr") for f in settings["filters"]):
        from ocr_vn.runtime import ValueFunction

        value_function = ValueFunction.load(settings["model"], threads=1)
    rows = []
    oracle_cache: dict = {}
    for planner in settings["planners"]:
        for policy in settings["policies"]:
            for name in settings["filters"]:
                spec = EpisodeSpec(
                    condition.obstacles, payload=condition.payload, friction=condition.friction,
                    planner=planner, policy=policy, filter=name, timeout=settings["timeout"], seed=trial,
                )  # fmt: skip
                result = run_episode(spec, value_function, oracle_cache=oracle_cache)
                rows.append(
                    {
                        "difficulty": difficulty, "trial": trial, "planner": planner, "policy": policy,
                        "filter": name, "outcome": result.outcome, "duration": round(result.duration, 3),
                        **{k: round(v, 5) for k, v in result.metrics.items()},
                        "payload": round(condition.payload, 5), "friction": round(condition.friction, 5),
                    }
                )  # fmt: skip
    _write_csv(Path(path), rows, FIELDS)
    return path


def read_rows(paths: list[Path]) -> list[dict[str, Any]]:
    rows = []
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                for key in ("duration", "v_bar", "r_bar", "q_bar", "payload", "friction"):
                    row[key] = float(row[key])
                row["trial"] = int(row["trial"])
                rows.append(row)
    return rows


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per (difficulty, planner, policy, filter): rates with Wilson intervals, and
    v_bar, r_bar, q_bar over the successful trials."""
    cells: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        cells.setdefault((row["difficulty"], row["planner"], row["policy"], row["filter"]), []).append(row)
    summary = []
    for (difficulty, planner, policy, name), members in cells.items():
        n = len(members)
        entry: dict[str, Any] = {
            "difficulty": difficulty,
            "planner": planner,
            "policy": policy,
            "filter": name,
            "trials": n,
        }
        for outcome in OUTCOMES:
            count = sum(m["outcome"] == outcome for m in members)
            lo, hi = wilson_interval(count, n)
            entry.update({outcome: count / n, f"{outcome}_lo": lo, f"{outcome}_hi": hi})
        successes = [m for m in members if m["outcome"] == "success"]
        for key in ("v_bar", "r_bar", "q_bar"):
            entry[key] = float(np.mean([m[key] for m in successes])) if successes else float("nan")
        summary.append(entry)
    return summary


def benchmark(cfg: DictConfig) -> list[dict[str, Any]]:
    """Runs the missing scenes in parallel, then aggregates everything under ``output_dir``."""
    settings = OmegaConf.to_container(cfg.benchmark, resolve=True)
    for name, values, allowed in (
        ("difficulties", settings["difficulties"], tuple(DIFFICULTIES)),
        ("planners", settings["planners"], PLANNERS),
        ("policies", settings["policies"], tuple(TRACKERS)),
        ("filters", settings["filters"], FILTERS),
    ):  # fmt: skip
        unknown = [v for v in values if v not in allowed]
        if unknown:
            raise ValueError(f"benchmark.{name}: {unknown} not found; available: {allowed}")
    if any(f.startswith("ocr") for f in settings["filters"]) and not Path(settings["model"]).is_file():
        raise FileNotFoundError(f"no exported model at {settings['model']}; run `make train`")
    out = Path(settings["output_dir"])
    (out / "trials").mkdir(parents=True, exist_ok=True)
    _check_settings(out, settings)
    tasks = [
        (difficulty, trial, out / "trials" / f"{difficulty}_{trial:04d}.csv")
        for difficulty in settings["difficulties"]
        for trial in range(settings["trials"])
    ]
    missing = [t for t in tasks if not t[2].exists()]
    log.info(
        "%d scenes, %d already done, %d to run on %d workers",
        len(tasks),
        len(tasks) - len(missing),
        len(missing),
        settings["workers"],
    )
    jobs = Parallel(n_jobs=settings["workers"], return_as="generator_unordered")(
        delayed(run_scene)(settings, difficulty, trial, str(path)) for difficulty, trial, path in missing
    )
    for _ in tqdm(jobs, total=len(missing), desc="scenes", unit="scene"):
        pass
    # every scene in the folder, so that the jobs of a multirun (one per difficulty, say) aggregate together
    rows = read_rows(sorted((out / "trials").glob("*.csv")))
    summary = aggregate(rows)
    _write_csv(out / "trials.csv", rows, FIELDS)
    _write_csv(out / "summary.csv", summary, list(summary[0]))
    from sim.report import write_report

    write_report(settings, rows, summary, out)
    log.info("report: %s", out / "report.md")
    return summary


def _check_settings(out: Path, settings: dict[str, Any]) -> None:
    """Trials of one output folder must come from one set of settings (else they would mix)."""
    import json

    path = out / "settings.json"
    stored = {k: settings[k] for k in ("seed", "timeout", "planners", "policies", "filters", "model")}
    if path.exists():
        previous = json.loads(path.read_text())
        differences = sorted(k for k in stored if previous.get(k) != stored[k])
        if differences:
            raise ValueError(
                f"{out} holds trials run with other settings ({differences}); use another output_dir"
            )
    else:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(stored, indent=2))
        os.replace(tmp, path)


def _write_csv(path: Path, rows: list[dict[str, Any]], fields) -> None:
    """Writes ``rows`` to ``path`` through a temporary name (the process id keeps parallel writers apart)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


@hydra.main(version_base="1.3", config_path="../conf", config_name="sim")
def main(cfg: DictConfig) -> None:
    benchmark(cfg)


if __name__ == "__main__":
    main()
