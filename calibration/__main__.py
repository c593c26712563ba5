"""``python -m calibration``: calibrate the trained value network (paper Theorem 1, SPEC section 7).

Draws N points from ``calibration.distribution``, computes every statistic of
``calibration.statistics`` for each eps, checks each on held-out points, and deploys the level
of ``calibration.score`` at ``calibration.deployed_eps``. Writes ``calibration.json``,
``report.md`` and the figures under ``calibration.output_dir``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from calibration.conformal import outlier_count, smallest_sample_size
from calibration.report import plot_predicted_vs_true, plot_scores, plot_value_slices, write_report
from calibration.scoring import Scores, score
from calibration.statistics import GUARANTEES, held_out_check, levels, statistic
from data.failure import signed_distance
from data.pairs import PairSampler, PreparedEnvironment, SamplingSpec
from data.store import MANIFEST, GridStore
from ocr_vn.checkpoint import file_sha256, load_network
from ocr_vn.spec import SCORES, CalibrationSpec
from ocr_vn.utils import atomic_write_text, check_integer

log = logging.getLogger(__name__)


def _check_settings(cfg: DictConfig) -> tuple[list[float], float]:
    eps = [float(e) for e in cfg.eps]
    beta = float(cfg.beta)
    num_points = check_integer("calibration.num_points", cfg.num_points)
    for value in (*eps, beta, float(cfg.deployed_eps)):
        if not 0 < value < 1:
            raise ValueError(f"eps and beta must lie in (0, 1), got {value} (eps {eps}, beta {beta})")
    if float(cfg.deployed_eps) not in eps:
        raise ValueError(f"calibration.deployed_eps={cfg.deployed_eps} must be one of calibration.eps={eps}")
    for e in eps:  # before scoring: a too-small N is known from the settings alone
        if num_points < smallest_sample_size(e, beta):
            outlier_count(num_points, e, beta)  # raises, naming the smallest N
    return eps, beta


DISTRIBUTIONS = {"uniform_free": 0.0, "near_obstacles": 1.0}  # name -> share of origins near obstacles


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _tabulate(
    scores: Scores, held_out: Scores, eps: list[float], beta: float, clip: float
) -> dict[str, dict[str, Any]]:
    """Every statistic's levels for each eps, with its held-out event frequency."""
    table = {}
    for name in SCORES:
        samples = statistic(name, scores.predicted, scores.true, clip)
        rows = []
        for e in eps:
            try:
                (level,) = levels(samples, [e], beta)
            except ValueError as err:  # this statistic's N is too small for (eps, beta)
                rows.append(
                    {"eps": e, "num_points": len(samples), "k": None, "delta": None, "note": str(err)}
                )
                continue
            check = held_out_check(name, held_out.predicted, held_out.true, level, clip)
            lo, hi = check.interval
            rows.append(
                {
                    "eps": e, "num_points": level.num_points, "k": level.k, "delta": _finite(level.delta),
                    "held_out": {"events": check.events, "points": check.points, "rate": check.rate,
                                 "lo": lo, "hi": hi},
                }
            )  # fmt: skip
        table[name] = {"num_points": len(samples), "guarantee": GUARANTEES[name], "levels": rows}
    return table


def calibrate(cfg: DictConfig) -> dict[str, Any]:
    """Scores the validation split, tabulates every statistic for each eps and checks each on
    held-out points; returns the summary (the deployed level under ``deployed``)."""
    settings = cfg.calibration
    eps, beta = _check_settings(settings)
    if settings.score not in SCORES:
        raise ValueError(f"calibration.score={settings.score!r} not found; available: {SCORES}")
    if settings.distribution not in DISTRIBUTIONS:
        raise ValueError(
            f"calibration.distribution={settings.distribution!r} not found; "
            f"available: {sorted(DISTRIBUTIONS)}"
        )
    check_integer("calibration.holdout_points", settings.holdout_points)
    trained = load_network(settings.checkpoint)
    store = GridStore(Path(settings.grids) / "val")
    data_spec = store.spec.deployment_spec(trained.spec.lidar, trained.spec.query_radius)
    trained.spec.require_match(
        data_spec, f"the checkpoint {trained.path}", f"the validation store {store.root}"
    )
    if trained.spec.lidar.num_rays != trained.net.config["num_rays"]:
        raise ValueError(
            f"num_rays: spec {trained.spec.lidar.num_rays}, network {trained.net.config['num_rays']}"
        )
    sampling = SamplingSpec(
        origins_per_environment=settings.origins_per_environment,
        states_per_origin=settings.states_per_origin,
        rel_radius=settings.calib_radius,
        lidar=trained.spec.lidar,
        near_fraction=DISTRIBUTIONS[settings.distribution],
        near_distance=settings.near_distance,
    )
    scores = score(
        trained.net, store, sampling, settings.num_points, seed=cfg.seed, chunk_points=settings.chunk_points
    )
    # independent draws of the same distribution (another seed), never used to choose delta
    held_out = score(
        trained.net, store, sampling, settings.holdout_points, seed=cfg.seed + 1,
        chunk_points=settings.chunk_points,
    )  # fmt: skip
    clip = float(settings.clip)
    table = _tabulate(scores, held_out, eps, beta, clip)
    chosen = table[settings.score]
    deployed = next(row for row in chosen["levels"] if row["eps"] == float(settings.deployed_eps))
    if deployed["delta"] is None:
        raise ValueError(
            f"calibration.score={settings.score} gives no finite delta at eps {deployed['eps']} "
            f"({deployed.get('note', 'fewer unsafe points than outliers')}); choose another score or eps"
        )
    calibration = CalibrationSpec(
        score=settings.score,
        distribution=settings.distribution,
        num_points=deployed["num_points"],
        beta=beta,
        eps=deployed["eps"],
        delta=deployed["delta"],
        calib_radius=settings.calib_radius,
        levels=tuple((row["eps"], row["delta"]) for row in chosen["levels"] if row["delta"] is not None),
    )
    true, predicted = scores.true, scores.predicted
    near = (true > -0.3) & (true < 0.5)
    summary = {
        "num_points": settings.num_points,
        "holdout_points": settings.holdout_points,
        "beta": beta,
        "calib_radius": settings.calib_radius,
        "distribution": settings.distribution,
        "clip": clip,
        "num_environments": len(store),
        "statistics": table,
        "deployed": asdict(calibration),
        "spec": trained.spec.to_dict(),
        "unsafe_fraction": float(np.mean(true <= 0)),
        "unsafe_predicted_safe": float(np.mean(predicted[true <= 0] > 0)) if np.any(true <= 0) else None,
        "near_boundary_mae": float(np.mean(np.abs(predicted[near] - true[near]))) if near.any() else None,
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
        "Calibration statistics": "scores.png",
        "Predicted versus true value": "predicted_vs_true.png",
        "Value and gradient around one origin": "value_slices.png",
    }
    plot_scores(scores, table, clip, out / figures["Calibration statistics"])
    plot_predicted_vs_true(scores, out / figures["Predicted versus true value"])
    environment = PreparedEnvironment.from_grid(store.load(store.indices[0]), store.spec.grid)
    sampler = PairSampler(store.spec.grid, store.spec.environments.robot_radius, sampling)
    # of a few free origins, the one closest to an obstacle shows the most of the value's shape
    origins = sampler.sample_origins(environment, np.random.default_rng(cfg.seed))
    origin = origins[np.argmin(signed_distance(origins[:, :2], environment.obstacles, 0.0))]
    plot_value_slices(
        trained.net, environment, store.spec.grid, trained.spec.lidar, origin, trained.spec.query_radius,
        out / figures["Value and gradient around one origin"],
    )  # fmt: skip
    write_report(summary, figures, out / "report.md")
    atomic_write_text(out / "calibration.json", json.dumps(summary, indent=2) + "\n")
    for name, entry in table.items():
        for row in entry["levels"]:
            delta = "   n/a  " if row["delta"] is None else f"{row['delta']:8.4f}"
            log.info("%-12s eps %-6g N %-8d delta %s m", name, row["eps"], row["num_points"], delta)
    log.info(
        "deployed delta %.4f m (%s score, eps %g, N %d); near-boundary MAE %s m; report: %s",
        calibration.delta, calibration.score, calibration.eps, calibration.num_points,
        f"{summary['near_boundary_mae']:.3f}" if summary["near_boundary_mae"] is not None else "n/a",
        out / "report.md",
    )  # fmt: skip
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig) -> None:
    calibrate(cfg)


if __name__ == "__main__":
    main()
