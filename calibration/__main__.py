"""``python -m calibration``: calibrate the trained value network (paper Theorem 1, docs/calibration.md).

Draws N independent points (each its own environment, origin, scan and state) from the calib
split under ``calibration.distribution``, computes every statistic of ``calibration.statistics``
for each eps with a bootstrap over the calibration environments, checks each on the test split
(environments that no stage fitted, selected or calibrated on), and deploys the level of
``calibration.score`` at ``calibration.deployed_eps``. Writes ``calibration.json``, ``report.md``
and the figures under ``calibration.output_dir``.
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

from calibration.breakdown import boundary_breakdown, near_boundary
from calibration.conformal import outlier_count, smallest_sample_size
from calibration.report import plot_predicted_vs_true, plot_scores, plot_value_slices, write_report
from calibration.scoring import Scores, equal_counts, independent_counts, score
from calibration.statistics import (
    GUARANTEES,
    bootstrap_levels,
    held_out_check,
    levels,
    members,
    percentile_interval,
    statistic,
)
from data.failure import signed_distance
from data.pairs import PairSampler, PreparedEnvironment, SamplingSpec
from data.store import MANIFEST, GridStore, manifest_differences
from ocr_vn.checkpoint import TrainedNetwork, load_network
from ocr_vn.spec import SCORES, CalibrationSpec
from ocr_vn.utils import atomic_write_text, check_integer, file_sha256

log = logging.getLogger(__name__)
# how the calibration's origins are placed: name -> share of origins near obstacles
DISTRIBUTIONS = {"uniform_free": 0.0, "near_obstacles": 1.0}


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
    if cfg.score not in SCORES:
        raise ValueError(f"calibration.score={cfg.score!r} not found; available: {SCORES}")
    if cfg.distribution not in DISTRIBUTIONS:
        raise ValueError(
            f"calibration.distribution={cfg.distribution!r} not found; available: {sorted(DISTRIBUTIONS)}"
        )
    check_integer("calibration.test_points_per_environment", cfg.test_points_per_environment)
    check_integer("calibration.bootstrap_reps", cfg.bootstrap_reps)
    if not 0 < float(cfg.delta_coverage) < 1:
        raise ValueError(f"calibration.delta_coverage must lie in (0, 1), got {cfg.delta_coverage}")
    return eps, beta


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _open_splits(settings: DictConfig, trained: TrainedNetwork) -> tuple[GridStore, GridStore]:
    """The calib and test splits, checked against each other and against the checkpoint's contract."""
    calib, test = (GridStore(Path(settings.grids) / split) for split in ("calib", "test"))
    for store in (calib, test):
        if len(store) == 0 or not store.complete:
            raise ValueError(
                f"the split at {store.root} holds {len(store)} of its {store.manifest['num_environments']} "
                f"environments; run `make data`"
            )
        data_spec = store.spec.deployment_spec(trained.spec.lidar, trained.spec.query_radius)
        trained.spec.require_match(data_spec, f"the checkpoint {trained.path}", f"the store {store.root}")
    differences = manifest_differences({**calib.manifest, "split": ""}, {**test.manifest, "split": ""})
    if differences:
        raise ValueError(
            f"the calib and test splits of {settings.grids} come from different configurations: "
            + "; ".join(differences)
        )
    return calib, test


def _concentration(samples: np.ndarray, labels: np.ndarray, delta: float) -> dict[str, int]:
    """How many environments hold the samples above delta, and how many the largest one holds."""
    above = labels[samples > delta]
    if len(above) == 0:
        return {"above": 0, "environments": 0, "largest": 0}
    _, counts = np.unique(above, return_counts=True)
    return {"above": len(above), "environments": len(counts), "largest": int(counts.max())}


def _tabulate(
    scores: Scores, test: Scores, calib_environments: np.ndarray, test_environments: np.ndarray,
    eps: list[float], beta: float, settings: DictConfig,
) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Every statistic's levels for each eps, with their bootstrap interval over the calibration
    environments and the test split's event frequency."""
    clip, reps, seed = float(settings.clip), int(settings.bootstrap_reps), int(settings.bootstrap_seed)
    table = {}
    for name in SCORES:
        samples = statistic(name, scores.predicted, scores.true, clip)
        labels = scores.environment[members(name, scores.true)]
        resampled = bootstrap_levels(samples, labels, calib_environments, eps, beta, reps, seed)
        rows = []
        for j, e in enumerate(eps):
            try:
                (level,) = levels(samples, [e], beta)
            except ValueError as err:  # this statistic's N is too small for (eps, beta)
                rows.append(
                    {"eps": e, "num_points": len(samples), "k": None, "delta": None, "note": str(err)}
                )
                continue
            lo, hi = percentile_interval(resampled[:, j], float(settings.delta_coverage))
            # None: no resample was large enough; a bound of None inside: minus infinity
            interval = None if np.isnan(lo) else [_finite(lo), _finite(hi)]
            check = held_out_check(
                name, test.predicted, test.true, test.environment, test_environments, level, clip,
                reps, seed,
            )  # fmt: skip
            rows.append(
                {
                    "eps": e, "num_points": level.num_points, "k": level.k, "delta": _finite(level.delta),
                    "interval": interval,
                    "bootstrap_failed": int(np.isnan(resampled[:, j]).sum()),
                    "concentration": _concentration(samples, labels, level.delta),
                    "held_out": {
                        "events": check.events, "points": check.points, "rate": check.rate,
                        "lo": check.interval[0], "hi": check.interval[1],
                        "environments": check.environments,
                        "environments_with_events": check.environments_with_events,
                    },
                }
            )  # fmt: skip
        table[name] = {"num_points": len(samples), "guarantee": GUARANTEES[name], "levels": rows}
    return table


def _deployed(
    table: dict[str, Any], settings: Any, beta: float, environments: int
) -> tuple[dict, CalibrationSpec]:
    """The deployed row (``calibration.score`` at ``calibration.deployed_eps``) and its contract entry."""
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
        num_environments=environments,
        interval=tuple(interval) if (interval := deployed["interval"]) and None not in interval else None,
    )
    return deployed, calibration


def _summary(
    cfg: DictConfig,
    beta: float,
    table: dict,
    calibration: CalibrationSpec,
    scores,
    test_scores,
    trained,
    calib,
    test,
) -> dict[str, Any]:
    """What ``calibration.json`` holds: settings, statistics, the deployed level, accuracy, provenance."""
    settings = cfg.calibration
    true, predicted = scores.true, scores.predicted
    near = near_boundary(true)
    return {
        "num_points": settings.num_points,
        "beta": beta,
        "calib_radius": settings.calib_radius,
        "distribution": settings.distribution,
        "clip": float(settings.clip),
        "num_environments": len(calib),
        "test": {
            "num_environments": len(test),
            "points_per_environment": settings.test_points_per_environment,
            "num_points": len(test_scores),
        },
        "bootstrap": {"reps": settings.bootstrap_reps, "delta_coverage": settings.delta_coverage},
        "statistics": table,
        "deployed": asdict(calibration),
        "spec": trained.spec.to_dict(),
        "unsafe_fraction": float(np.mean(true <= 0)),
        "unsafe_predicted_safe": float(np.mean(predicted[true <= 0] > 0)) if np.any(true <= 0) else None,
        "near_boundary_mae": float(np.mean(np.abs(predicted[near] - true[near]))) if near.any() else None,
        "near_boundary_breakdown": boundary_breakdown(scores),
        "score_mean": float(np.mean(scores.scores)),
        "score_std": float(np.std(scores.scores)),
        "score_max": float(np.max(scores.scores)),
        "model": str(trained.path),
        "model_sha256": trained.sha256,
        "data_manifest_sha256": file_sha256(calib.root / MANIFEST),
        "test_manifest_sha256": file_sha256(test.root / MANIFEST),
        "seed": cfg.seed,
    }


def _write_outputs(out: Path, summary: dict, table: dict, scores, trained, calib, sampling, cfg) -> None:
    """The figures, ``report.md`` and ``calibration.json`` under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "Calibration statistics": "scores.png",
        "Predicted versus true value": "predicted_vs_true.png",
        "Value and gradient around one origin": "value_slices.png",
    }
    plot_scores(scores, table, float(cfg.calibration.clip), out / figures["Calibration statistics"])
    plot_predicted_vs_true(scores, out / figures["Predicted versus true value"])
    environment = PreparedEnvironment.from_grid(calib.load(calib.indices[0]), calib.spec.grid)
    sampler = PairSampler(calib.spec.grid, calib.spec.environments.robot_radius, sampling)
    # of a few free origins, the one closest to an obstacle shows the most of the value's shape
    origins = sampler.sample_origins(environment, np.random.default_rng(cfg.seed))
    origin = origins[np.argmin(signed_distance(origins[:, :2], environment.obstacles, 0.0))]
    plot_value_slices(
        trained.net, environment, calib.spec.grid, trained.spec.lidar, origin, trained.spec.query_radius,
        out / figures["Value and gradient around one origin"],
    )  # fmt: skip
    write_report(summary, figures, out / "report.md")
    atomic_write_text(out / "calibration.json", json.dumps(summary, indent=2) + "\n")


def _log_levels(table: dict, coverage: float) -> None:
    """One line per statistic and eps: N, delta and its bootstrap interval."""
    for name, entry in table.items():
        for row in entry["levels"]:
            delta = (
                f"{row['delta']:8.4f}"
                if row["delta"] is not None
                else "   n/a  "
                if "note" in row
                else "    -inf"
            )
            interval = row.get("interval") or ["n/a", "n/a"]
            spread = ", ".join(f"{v:6.3f}" if isinstance(v, float) else f"{v or '-inf':>6}" for v in interval)
            log.info(
                "%-12s eps %-6g N %-8d delta %s m  %s interval [%s] m",
                name, row["eps"], row["num_points"], delta, f"{coverage:.0%}", spread,
            )  # fmt: skip


def calibrate(cfg: DictConfig) -> dict[str, Any]:
    """Scores the calib split, tabulates every statistic for each eps with its bootstrap interval,
    checks each on the test split; returns the summary (the deployed level under ``deployed``)."""
    settings = cfg.calibration
    eps, beta = _check_settings(settings)
    trained = load_network(settings.checkpoint)
    if trained.spec.lidar.num_rays != trained.net.config["num_rays"]:
        raise ValueError(
            f"num_rays: spec {trained.spec.lidar.num_rays}, network {trained.net.config['num_rays']}"
        )
    calib, test = _open_splits(settings, trained)
    sampling = SamplingSpec(
        rel_radius=settings.calib_radius,
        lidar=trained.spec.lidar,
        near_fraction=DISTRIBUTIONS[settings.distribution],
        near_distance=settings.near_distance,
    )
    chunk = settings.chunk_points
    scores = score(
        trained.net, calib, sampling, independent_counts(calib, settings.num_points, cfg.seed), cfg.seed,
        chunk, desc="scoring calib",
    )  # fmt: skip
    test_scores = score(
        trained.net, test, sampling, equal_counts(test, settings.test_points_per_environment), cfg.seed,
        chunk, desc="scoring test",
    )  # fmt: skip
    calib_environments, test_environments = np.asarray(calib.indices), np.asarray(test.indices)
    table = _tabulate(scores, test_scores, calib_environments, test_environments, eps, beta, settings)
    deployed, calibration = _deployed(table, settings, beta, len(calib))
    summary = _summary(cfg, beta, table, calibration, scores, test_scores, trained, calib, test)
    out = Path(settings.output_dir)
    _write_outputs(out, summary, table, scores, trained, calib, sampling, cfg)
    _log_levels(table, float(settings.delta_coverage))
    log.info(
        "deployed delta %.4f m (%s score, eps %g, N %d of %d environments); near-boundary MAE %s m; "
        "report: %s",
        calibration.delta, calibration.score, calibration.eps, calibration.num_points, len(calib),
        f"{summary['near_boundary_mae']:.3f}" if summary["near_boundary_mae"] is not None else "n/a",
        out / "report.md",
    )  # fmt: skip
    check = deployed["held_out"]
    log.info(
        "test split: its event in %d of %d points (rate %.4f, 95 %% interval [%.4f, %.4f]), "
        "in %d of %d environments",
        check["events"], check["points"], check["rate"], check["lo"], check["hi"],
        check["environments_with_events"], check["environments"],
    )  # fmt: skip
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig) -> None:
    calibrate(cfg)


if __name__ == "__main__":
    main()
