"""``python -m sim.apps.episode``: one configured episode, its figure and, on request, its video and log.

python -m sim.apps.episode planner=NVE filter.name=ocr video.enabled=true log=true bag=true
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from ocr_vn.runtime import ValueFunction
from ocr_vn.spec import DeploymentSpec
from sim.arena import sample_obstacles
from sim.benchmark.conditions import Condition, trial_condition
from sim.benchmark.spec import speed_limit_of
from sim.episode import run_episode
from sim.filter_settings import FilterSettings
from sim.filters import filter_kind
from sim.types import EpisodeResult, EpisodeSpec
from sim.viz.bag import write_bag
from sim.viz.figure import plot_episode
from sim.viz.log import write_log
from sim.viz.video import CAMERAS, write_video

log = logging.getLogger(__name__)


def episode_from_config(cfg: DictConfig) -> EpisodeSpec:
    """The ``EpisodeSpec`` of an ``episode.yaml`` config: its obstacles, payload and friction, or
    with ``scene.family`` set, that benchmark scene's (its movers, boxes, patches, bumps and pushes,
    start and goal too), drawn from ``seed`` and run
    with the planner seeded by the scene's index, as the benchmark runs it."""
    obstacles = cfg.obstacles
    obstacles = (
        sample_obstacles(np.random.default_rng(cfg.seed))
        if obstacles is None
        else np.asarray(obstacles, dtype=float)
    )
    scene = cfg.get("scene") or {}
    condition = (
        Condition(obstacles, cfg.payload, cfg.friction)
        if scene.get("family") is None
        else trial_condition(cfg.seed, scene.variant, scene.trial, scene.family)
    )
    return EpisodeSpec(
        **condition.episode_fields(), planner=cfg.planner, policy=cfg.policy, filter=cfg.filter.name,
        timeout=cfg.timeout, pose_noise=tuple(cfg.pose_noise), walls=cfg.walls,
        seed=cfg.seed if scene.get("family") is None else scene.trial,
        objective=cfg.filter.objective, delta=cfg.filter.delta,
        speed_limit=speed_limit_of(cfg.filter), filter_settings=FilterSettings.from_config(cfg.filter),
        abs_dir=cfg.abs_dir,
    )  # fmt: skip


def load_model(cfg: DictConfig, spec: EpisodeSpec) -> ValueFunction | None:
    """The exported model at ``cfg.onnx`` when the filter reads it, else None."""
    return (
        ValueFunction.load(cfg.onnx, batch_invariant=True) if filter_kind(spec.filter).needs_model else None
    )


def episode(cfg: DictConfig) -> EpisodeResult:
    """Runs the configured episode and writes its figure (and, on request, its video, its MCAP
    log and its ROS 2 bag) under ``cfg.output_dir``."""
    spec = episode_from_config(cfg)
    if cfg.video.enabled and cfg.video.camera not in CAMERAS:
        raise ValueError(f"video.camera must be one of {CAMERAS}, got {cfg.video.camera!r}")
    value_function = load_model(cfg, spec)
    result = run_episode(spec, value_function)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot_episode(spec, result, out / "episode.png")
    log.info(
        "%s/%s + %s: %s after %.1f s; v_bar %.2f m/s, r_bar %.2f, q_bar %.2f m; figure %s",
        spec.planner, spec.policy, spec.filter, result.outcome, result.duration, result.metrics["v_bar"],
        result.metrics["r_bar"], result.metrics["q_bar"], out / "episode.png",
    )  # fmt: skip
    lidar = DeploymentSpec().lidar if value_function is None else value_function.spec.lidar
    if cfg.video.enabled:
        path = write_video(spec, result, out / "episode.mp4", camera=cfg.video.camera, lidar=lidar)
        log.info("video %s", path)
    if cfg.log:
        log.info("log %s (open it in Foxglove)", write_log(spec, result, out / "episode.mcap", lidar=lidar))
    if cfg.bag:
        path = write_bag(spec, result, out / "episode_bag", lidar=lidar, overwrite=True)
        log.info("bag %s (ros2 bag play, or python -m ocr_node.bag)", path)
    return result


@hydra.main(version_base="1.3", config_path="../../conf", config_name="episode")
def main(cfg: DictConfig) -> None:
    episode(cfg)


if __name__ == "__main__":
    main()
