"""The benchmark's runner: the paper's Table III in MuJoCo (paper section VI; docs/benchmark.md).

Trials run over difficulty (Table V) x controller (planner + low-level policy) x filter (x delta,
``benchmark.deltas``, for the filters whose level a sweep overrides). Trial i of a difficulty is
one scene (``sim.benchmark.conditions``), shared by every controller and filter. Work is split by scene: one
task runs every episode of its scene (with ``benchmark.engine=lockstep``, the default, one task
runs a batch of ``lockstep_scenes`` scenes whose episodes advance together,
``sim.benchmark.lockstep``, with the same trials as the serial engine bit for bit), sharing the
oracle's exact grids (kept in ``oracle_dir``, which every benchmark shares), saves the trajectories
of the first ``saved_scenes`` scenes and writes ``trials/<difficulty>_<i>.csv`` last (in lockstep, as soon as
the scene's last episode ends), so a rerun runs only the scenes without one and never
duplicates one. The aggregation reads every scene file in the folder and writes ``trials.csv``,
``summary.csv`` and the calibrated levels, and ``sim.benchmark.report`` turns what is on disk into
``report.md`` and the figures, so the jobs of a Hydra multirun fill and report one table: shards
of the scenes (``-m hydra/launcher=joblib benchmark.shards=4 benchmark.shard=0,1,2,3``, or
``hydra/launcher=submitit_slurm`` on a cluster) are merged when the multirun ends
(``sim.benchmark.merge``), and a sweep over difficulties reports after each job. The file layout
is ``sim.benchmark.results``'s.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from omegaconf import DictConfig
from tqdm import tqdm

from ocr_vn.runtime import ValueFunction
from ocr_vn.utils import atomic_write_text, wilson_interval
from sim.benchmark.conditions import Condition, scene_family, trial_condition
from sim.benchmark.lockstep import lockstep_results
from sim.benchmark.moving import moved_into, write_stopping
from sim.benchmark.report import write_report
from sim.benchmark.results import (
    TRIAL_FIELDS,
    SceneTrajectories,
    Trajectory,
    read_csv,
    write_csv,
    write_trajectories,
)
from sim.benchmark.spec import CODE_KEY, BenchmarkSpec
from sim.episode import run_episode
from sim.filters.grids import OracleGrids
from sim.types import OUTCOMES, EpisodeResult, EpisodeSpec

log = logging.getLogger(__name__)
# the committed model behind the README's tables (docs/results/reference), relative to the repository
REFERENCE_MODEL = "docs/results/reference/ocr_vn.onnx"
# XLA's multi-threaded CPU kernels spin on the second core while a worker solves an oracle grid
# there: on 2 cores a fused solve alone costs twice the CPU (0.58 against 0.26 s) and two solves at
# once run about 10 % slower (bench/bench_oracle.py), time the other worker's episodes would use
SINGLE_THREADED_XLA = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
SUCCESS_METRICS = ("v_bar", "r_bar", "q_bar")  # paper VI-C: over the successful trials
# over every trial that has one
TRIAL_METRICS = ("stall", "first_intervention", "deviation", "clipped", "overspeed", "excess_speed")


def _row(
    difficulty: str, trial: int, condition: Condition, spec: EpisodeSpec, result: EpisodeResult
) -> dict[str, Any]:
    scene = {
        key: None if value is None else round(value, 5)
        for key, value in (("obstacle_speed", condition.obstacle_speed), ("drop_gap", condition.drop_gap))
    }
    return {
        "difficulty": difficulty, "trial": trial, "planner": spec.planner, "policy": spec.policy,
        "filter": spec.filter, "delta": None if result.delta is None else round(result.delta, 6),
        "objective": spec.objective, "outcome": result.outcome, "duration": round(result.duration, 3),
        **{k: round(v, 5) for k, v in result.metrics.items()},
        "payload": round(spec.payload, 5), "friction": round(spec.friction, 5), **scene,
    }  # fmt: skip


def run_scene(settings: BenchmarkSpec, difficulty: str, trial: int) -> Path:
    """Every episode of one scene, one after another; writes the scene's files (``write_scene``)."""
    condition = trial_condition(settings.seed, difficulty, trial, settings.family)
    value_function = (
        ValueFunction.load(settings.onnx, threads=1, batch_invariant=True) if settings.needs_model else None
    )
    grids = OracleGrids(settings.oracle_folder)
    specs = list(settings.episodes(condition, trial))
    results = [run_episode(spec, value_function, grids) for spec in specs]
    return write_scene(settings, difficulty, trial, condition, specs, results)


def run_scenes_in_lockstep(settings: BenchmarkSpec, scenes: list[tuple[str, int]]) -> list[Path]:
    """Every episode of ``scenes`` (difficulty, trial) in lockstep (``sim.benchmark.lockstep``);
    each scene's files are written as soon as its last episode ends, so a killed run keeps them."""
    value_function = (
        ValueFunction.load(settings.onnx, threads=1, batch_invariant=True) if settings.needs_model else None
    )
    conditions = {scene: trial_condition(settings.seed, *scene, settings.family) for scene in scenes}
    specs, owners = [], []
    for scene in scenes:
        for spec in settings.episodes(conditions[scene], scene[1]):
            specs.append(spec)
            owners.append(scene)
    pending = Counter(owners)
    finished: dict[tuple[str, int], dict[int, EpisodeResult]] = {scene: {} for scene in scenes}
    written = []
    for index, result in lockstep_results(specs, value_function, OracleGrids(settings.oracle_folder)):
        scene = owners[index]
        finished[scene][index] = result
        pending[scene] -= 1
        if pending[scene] == 0:
            done = sorted(finished.pop(scene).items())
            written.append(
                write_scene(
                    settings, *scene, conditions[scene], [specs[i] for i, _ in done], [r for _, r in done]
                )
            )
    return written


def write_scene(
    settings: BenchmarkSpec,
    difficulty: str,
    trial: int,
    condition: Condition,
    specs: list[EpisodeSpec],
    results: list[EpisodeResult],
) -> Path:
    """Writes one scene's trajectories (if saved) and then its rows, atomically; returns the rows' file."""
    out = Path(settings.output_dir)
    rows, saved = [], []
    for spec, result in zip(specs, results, strict=True):
        rows.append(_row(difficulty, trial, condition, spec, result))
        if trial < settings.saved_scenes:
            saved.append(
                Trajectory(
                    spec.planner,
                    spec.policy,
                    spec.filter,
                    result.delta,
                    result.outcome,
                    result.poses,
                    result.active,
                )
            )
    name = f"{difficulty}_{trial:04d}"
    if saved:  # every episode of a scene shares its goal
        scene = SceneTrajectories(condition.obstacles, np.asarray(spec.goal), spec.goal_radius, saved)
        write_trajectories(out / "trajectories" / f"{name}.npz", scene)
    path = out / "trials" / f"{name}.csv"
    write_csv(path, rows, TRIAL_FIELDS)
    return path


def _mean(values: list[float | None]) -> float:
    """The mean of the finite values, NaN when there are none."""
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per (difficulty, planner, policy, filter, delta).

    Outcome rates with 95 % Wilson intervals, and likewise ``collision_moving``: the collisions
    that found the robot moving (``contact_speed`` above the stall detector's speed; a row without
    one counts as moving); v_bar, r_bar and q_bar (the mean of each trial's
    minimum clearance) over the successful trials (paper VI-C); stall, first_intervention,
    deviation and clipped averaged over the trials where they are defined.
    """
    cells: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        key = (row["difficulty"], row["planner"], row["policy"], row["filter"], row.get("delta"))
        cells.setdefault(key, []).append(row)
    summary = []
    for (difficulty, planner, policy, name, delta), members in cells.items():
        n = len(members)
        entry: dict[str, Any] = {
            "difficulty": difficulty, "planner": planner, "policy": policy, "filter": name, "delta": delta,
            "trials": n,
        }  # fmt: skip
        for outcome in OUTCOMES:
            count = sum(m["outcome"] == outcome for m in members)
            lo, hi = wilson_interval(count, n)
            entry.update({outcome: count / n, f"{outcome}_lo": lo, f"{outcome}_hi": hi})
        count = sum(moved_into(m) for m in members)
        lo, hi = wilson_interval(count, n)
        entry.update({"collision_moving": count / n, "collision_moving_lo": lo, "collision_moving_hi": hi})
        successes = [m for m in members if m["outcome"] == "success"]
        for key in SUCCESS_METRICS:
            entry[key] = _mean([m[key] for m in successes])
        for key in TRIAL_METRICS:
            entry[key] = _mean([m.get(key) for m in members])
        summary.append(entry)
    return summary


def benchmark(cfg: DictConfig) -> list[dict[str, Any]] | None:
    """Runs the missing scenes of this job's shard in parallel, then (for a job of one shard) the
    report of everything under ``output_dir`` (``merge``); returns its summary (None: a shard)."""
    settings = BenchmarkSpec.from_config(cfg)
    if settings.needs_model and not Path(settings.onnx).is_file():
        raise FileNotFoundError(
            f"no exported model at {settings.onnx}; run `make train`, or pass "
            f"benchmark.onnx={REFERENCE_MODEL} (the reference model, which `make sim` uses without one)"
        )
    out = Path(settings.output_dir)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    check_settings(out, settings)
    run_missing(settings)
    if settings.shards > 1:
        log.info("shard %d of %d done; the multirun's end merges the shards", settings.shard, settings.shards)
        return None
    return merge(settings)


def single_threaded_xla() -> None:
    """Sets ``SINGLE_THREADED_XLA`` in ``XLA_FLAGS`` for the grid solves of this process and of the
    workers it starts (before JAX's first computation), unless the flags already choose."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags and "intra_op_parallelism_threads" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {SINGLE_THREADED_XLA}".strip()


def run_missing(settings: BenchmarkSpec) -> None:
    """Runs the scenes of ``settings.scenes()`` that have no file yet, on ``settings.workers`` processes."""
    single_threaded_xla()
    out = Path(settings.output_dir)
    tasks = settings.scenes()
    missing = [(d, i) for d, i in tasks if not (out / "trials" / f"{d}_{i:04d}.csv").exists()]
    log.info(
        "%d scenes (shard %d of %d), %d already done, %d to run on %d workers (%s)",
        len(tasks), settings.shard, settings.shards, len(tasks) - len(missing), len(missing),
        settings.workers, settings.engine,
    )  # fmt: skip
    if settings.engine == "lockstep":
        # batches of at most lockstep_scenes, as even as the workers need (no worker left with a short tail)
        count = -(-len(missing) // settings.lockstep_scenes)
        count = -(-count // settings.workers) * settings.workers
        batches = [part for part in (missing[i::count] for i in range(count)) if part]
        jobs = (delayed(run_scenes_in_lockstep)(settings, batch) for batch in batches)
    else:
        jobs = (delayed(run_scene)(settings, difficulty, trial) for difficulty, trial in missing)
    with tqdm(total=len(missing), desc="scenes", unit="scene") as progress:
        for written in Parallel(n_jobs=settings.workers, return_as="generator_unordered")(jobs):
            progress.update(len(written) if isinstance(written, list) else 1)


def merge(settings: BenchmarkSpec) -> list[dict[str, Any]]:
    """Aggregates every scene file in ``settings.output_dir`` (every shard's and every job's of a
    multirun) into ``trials.csv``, ``summary.csv``, the calibrated levels and the report."""
    out = Path(settings.output_dir)
    rows = read_csv(sorted((out / "trials").glob("*.csv")))
    if not rows:
        raise FileNotFoundError(f"no scene files under {out / 'trials'}: nothing to report")
    summary = aggregate(rows)
    write_csv(out / "trials.csv", rows, TRIAL_FIELDS)
    write_csv(out / "summary.csv", summary, list(summary[0]))
    if settings.needs_model:
        _write_levels(out / "calibration_levels.json", ValueFunction.load(settings.onnx))
    if set(settings.difficulties) & set(scene_family(settings.family).stopping):
        write_stopping(out, list(settings.policies))
    write_report(out)
    log.info("report: %s", out / "report.md")
    return summary


def _write_levels(path: Path, value_function: ValueFunction) -> None:
    """The model's calibrated levels (``{score: [{"eps", "delta"}]}``) and its deployed delta."""
    levels = {
        "deployed": value_function.delta,
        "statistics": value_function.metadata.get("calibration_statistics", {}),
    }
    atomic_write_text(path, json.dumps(levels, indent=2))


def check_settings(out: Path, settings: BenchmarkSpec) -> None:
    """Trials of one output folder must come from one set of settings (else they would mix)."""
    path = out / "settings.json"
    stored = settings.stored()
    if path.exists():
        previous = json.loads(path.read_text())
        code = previous.pop(CODE_KEY, None)
        there, now = _flat(previous), _flat({k: v for k, v in stored.items() if k != CODE_KEY})
        differences = sorted(k for k in there.keys() | now.keys() if there.get(k) != now.get(k))
        if differences:
            named = "; ".join(f"{k}: {there.get(k)!r} there, {now.get(k)!r} now" for k in differences)
            raise ValueError(
                f"{out} holds trials run with other settings ({named}); use another benchmark.output_dir"
            )
        if code != stored[CODE_KEY]:
            log.warning(
                "%s was started by code %s; resuming with %s (no setting differs)",
                out,
                code,
                stored[CODE_KEY],
            )
    else:
        atomic_write_text(path, json.dumps(stored, indent=2))


def _flat(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested settings as one level of dotted keys (``filter_settings.lead``), so that a refusal names
    the very field that differs."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict) and value:
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat
