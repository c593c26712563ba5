"""``python -m calibration``: calibrate the trained value network (paper Theorem 1, SPEC section 7).

Writes ``calibration.json``, ``report.md`` and the figures under ``calibration.output_dir``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from calibration.conformal import calibration_level, outlier_count, smallest_sample_size
from calibration.report import plot_predicted_vs_true, plot_scores, plot_value_slices, write_report
from calibration.scoring import score
from data.failure import signed_distance
from data.geometry import LidarSpec
from data.pairs import PairSampler, PreparedEnvironment, SamplingSpec
from data.store import MANIFEST, GridStore
from ocr_vn.checkpoint import file_sha256, load_network

log = logging.getLogger(__name__)


def _check_settings(cfg: DictConfig) -> tuple[list[float], float]:
    eps = [float(e) for e in cfg.eps]
    beta = float(cfg.beta)
    num_points = cfg.num_points
    if isinstance(num_points, bool) or not isinstance(num_points, int) or num_points < 1:
        raise ValueError(f"calibration.num_points must be a positive integer, got {num_points!r}")
    for value in (*eps, beta, float(cfg.deployed_eps)):
        if not 0 < value < 1:
            raise ValueError(f"eps and beta must lie in (0, 1), got {value} (eps {eps}, beta {beta})")
    if float(cfg.deployed_eps) not in eps:
        raise ValueError(f"calibration.deployed_eps={cfg.deployed_eps} must be one of calibration.eps={eps}")
    for e in eps:  # before scoring: a too-small N is known from the settings alone
        if num_points < smallest_sample_size(e, beta):
            outlier_count(num_points, e, beta)  # raises, naming the smallest N
    return eps, beta


def _check_inputs(trained_spec: dict[str, Any], store: GridStore, net_config: dict[str, Any]) -> None:
    ranges = store.spec.environments
    wanted = {
        "disturbance_bound_lo": [ranges.dbar_xy[0], ranges.dbar_theta[0]],
        "disturbance_bound_hi": [ranges.dbar_xy[1], ranges.dbar_theta[1]],
        "robot_radius": ranges.robot_radius,
    }
    differences = [
        f"{key}: model {trained_spec.get(key)!r}, data {value!r}"
        for key, value in wanted.items()
        if trained_spec.get(key) != value
    ]
    if trained_spec["lidar"]["num_rays"] != net_config["num_rays"]:
        differences.append(
            f"num_rays: spec {trained_spec['lidar']['num_rays']}, network {net_config['num_rays']}"
        )
    if differences:
        raise ValueError(
            f"the model and the validation data disagree on their inputs: {'; '.join(differences)}"
        )


def calibrate(cfg: DictConfig) -> dict[str, Any]:
    """Scores the validation split and computes k and delta for each eps; returns the summary."""
    settings = cfg.calibration
    eps, beta = _check_settings(settings)
    trained = load_network(settings.checkpoint)
    store = GridStore(Path(settings.grids) / "val")
    _check_inputs(trained.input_spec, store, trained.net.config)
    lidar = LidarSpec(**trained.input_spec["lidar"])
    sampling = SamplingSpec(
        origins_per_environment=settings.origins_per_environment,
        states_per_origin=settings.states_per_origin,
        rel_radius=settings.calib_radius,
        lidar=lidar,
    )
    scores = score(
        trained.net, store, sampling, settings.num_points, seed=cfg.seed, chunk_points=settings.chunk_points
    )
    levels = []
    for e in eps:
        k = outlier_count(settings.num_points, e, beta)
        levels.append({"eps": e, "k": k, "delta": calibration_level(scores.scores, k)})
    deployed = next(level for level in levels if level["eps"] == float(settings.deployed_eps))
    summary = {
        "num_points": settings.num_points,
        "beta": beta,
        "calib_radius": settings.calib_radius,
        "num_environments": len(store),
        "levels": levels,
        "deployed": {"eps": deployed["eps"], "delta": deployed["delta"]},
        "score_mean": float(np.mean(scores.scores)),
        "score_std": float(np.std(scores.scores)),
        "score_max": float(np.max(scores.scores)),
        "model": str(trained.path),
        "model_sha256": trained.sha256,
        "data_manifest_sha256": file_sha256(store.root / MANIFEST),
        "seed": cfg.seed,
    }

    out = Path(settings.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "Conformal scores": "scores.png",
        "Predicted versus true value": "predicted_vs_true.png",
        "Value and gradient around one origin": "value_slices.png",
    }
    plot_scores(scores, levels, out / figures["Conformal scores"])
    plot_predicted_vs_true(scores, out / figures["Predicted versus true value"])
    environment = PreparedEnvironment.from_grid(store.load(store.indices[0]), store.spec.grid)
    sampler = PairSampler(store.spec.grid, store.spec.environments.robot_radius, sampling)
    # of a few free origins, the one closest to an obstacle shows the most of the value's shape
    origins = sampler.sample_origins(environment, np.random.default_rng(cfg.seed))
    origin = origins[np.argmin(signed_distance(origins[:, :2], environment.obstacles, 0.0))]
    plot_value_slices(
        trained.net, environment, store.spec.grid, lidar, origin, trained.input_spec["rel_radius"],
        out / figures["Value and gradient around one origin"],
    )  # fmt: skip
    write_report(summary, figures, out / "report.md")
    tmp = out / f".calibration.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    os.replace(tmp, out / "calibration.json")
    for level in levels:
        log.info("eps %-6g k %-9d delta %.4f m", level["eps"], level["k"], level["delta"])
    log.info(
        "deployed delta %.4f m (eps %g); report: %s", deployed["delta"], deployed["eps"], out / "report.md"
    )
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig) -> None:
    calibrate(cfg)


if __name__ == "__main__":
    main()
