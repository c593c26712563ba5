"""``python -m sim.benchmark.replay``: videos and logs of a benchmark cell's worst trials, replayed exactly.

Episodes are pure functions of their spec (scene, controller, filter, seed), so the benchmark keeps
one row per trial and this stage reruns the ``replay.worst`` worst trials of one cell
(``replay.planner``/``replay.policy``/``replay.filter``, at ``replay.delta`` for a delta sweep)
to write ``<difficulty>_<trial>.mp4`` and, with ``replay.log``, ``.mcap`` under
``<benchmark.output_dir>/replay/``. Worst first: collisions and falls, then timeouts, then
successes; within each, the smallest minimum clearance. The benchmark itself never renders, so
it costs nothing when nobody asks.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import hydra
from matplotlib.image import imsave
from omegaconf import DictConfig

from ocr_vn.runtime import ValueFunction
from ocr_vn.spec import DeploymentSpec
from ocr_vn.utils import check_integer
from sim.benchmark.conditions import trial_condition
from sim.benchmark.results import read_csv
from sim.benchmark.runner import check_settings
from sim.benchmark.spec import BenchmarkSpec
from sim.episode import run_episode
from sim.types import EpisodeResult
from sim.viz.log import write_log
from sim.viz.video import closest_frame, write_video

log = logging.getLogger(__name__)
SEVERITY = {"collision": 0, "fall": 0, "timeout": 1, "success": 2}


def film_scene(
    value_function: ValueFunction,
    onnx: str,
    scene: tuple[str, str, int],
    controller: tuple[str, str, str],
    timeout: float,
    video: Path,
    frame: Path,
) -> EpisodeResult:
    """Runs one benchmark scene's episode as the benchmark runs it and writes its video and the
    frame at its closest approach (``sim.viz.video.closest_frame``).

    Args:
        value_function, onnx: the exported model and its path (as ``BenchmarkSpec.onnx``).
        scene: (family, variant, trial) of seed 0's scenes.
        controller: (planner, policy, filter).
        timeout: s.
        video, frame: where the MP4 and the PNG go.
    """
    family, variant, trial = scene
    planner, policy, name = controller
    settings = BenchmarkSpec(
        onnx=onnx, output_dir="unused", family=family, difficulties=(variant,), planners=(planner,),
        policies=(policy,), filters=(name,), timeout=timeout,
    )  # fmt: skip
    (spec,) = settings.episodes(trial_condition(0, variant, trial, family), trial)
    result = run_episode(spec, value_function)
    write_video(spec, result, video, lidar=value_function.spec.lidar)
    imsave(frame, closest_frame(spec, result, lidar=value_function.spec.lidar))
    return result


def worst_trials(rows: list[dict[str, Any]], count: int) -> list[dict[str, Any]]:
    """The ``count`` worst rows: by outcome (collision or fall, timeout, success), then clearance."""
    return sorted(rows, key=lambda r: (SEVERITY.get(r["outcome"], 0), r.get("q_bar") or 0.0))[:count]


def replay(cfg: DictConfig) -> list[Path]:
    """Reruns the chosen cell's worst trials; returns the files written."""
    settings, chosen = BenchmarkSpec.from_config(cfg), cfg.replay
    count = check_integer("replay.worst", chosen.worst)
    out = Path(settings.output_dir)
    check_settings(out, settings)  # the trials on disk came from these settings
    rows = read_csv(sorted((out / "trials").glob("*.csv")))
    cell = [
        r for r in rows
        if (r["planner"], r["policy"], r["filter"]) == (chosen.planner, chosen.policy, chosen.filter)
        and (chosen.delta is None or r["delta"] == chosen.delta)
    ]  # fmt: skip
    if not cell:
        raise ValueError(
            f"{out} holds no trials of {chosen.planner}/{chosen.policy} + {chosen.filter}"
            f"{'' if chosen.delta is None else f' at delta {chosen.delta}'}; run `make sim` first"
        )
    value_function = (
        ValueFunction.load(settings.onnx, threads=1, batch_invariant=True) if settings.needs_model else None
    )
    lidar = DeploymentSpec().lidar if value_function is None else value_function.spec.lidar
    written = []
    for row in worst_trials(cell, count):
        condition = trial_condition(settings.seed, row["difficulty"], row["trial"], settings.family)
        spec = next(
            s for s in settings.episodes(condition, row["trial"])
            if (s.planner, s.policy, s.filter) == (row["planner"], row["policy"], row["filter"])
            and (s.delta is None or s.delta == row["delta"])
        )  # fmt: skip
        result = run_episode(spec, value_function)
        stem = (
            out
            / "replay"
            / f"{chosen.planner}_{chosen.policy}_{chosen.filter}_{row['difficulty']}_{row['trial']:04d}"
        )
        written.append(write_video(spec, result, stem.with_suffix(".mp4"), camera=chosen.camera, lidar=lidar))
        if chosen.log:
            written.append(write_log(spec, result, stem.with_suffix(".mcap"), lidar=lidar))
        log.info(
            "%s trial %d: %s (recorded %s), %s",
            row["difficulty"],
            row["trial"],
            result.outcome,
            row["outcome"],
            stem,
        )
    return written


@hydra.main(version_base="1.3", config_path="../../conf", config_name="replay")
def main(cfg: DictConfig) -> None:
    replay(cfg)


if __name__ == "__main__":
    main()
