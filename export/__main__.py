"""``python -m export``: write ``ocr_vn.onnx`` with its metadata, after checking it (docs/export.md)."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import onnx
from omegaconf import DictConfig

from data.pairs import GridCache, PairSampler, SamplingSpec
from data.store import GridStore
from export.checks import Tolerances, check_export
from export.graph import export_onnx, seal
from ocr_vn.checkpoint import TrainedNetwork, load_network
from ocr_vn.runtime.value_function import ValueFunction
from ocr_vn.spec import CalibrationSpec, DeploymentSpec
from ocr_vn.utils import atomic_write, file_sha256

log = logging.getLogger(__name__)
BEARINGS = "heading + linspace(-pi, pi, num_rays, endpoint=False), counter-clockwise, rad"


def deployment_metadata(
    trained: TrainedNetwork, calibration: dict[str, Any] | None, train_config_sha256: str | None
) -> dict[str, Any]:
    """Everything a deployer must not get wrong, as JSON-ready values (docs/export.md).

    ``spec`` is the deployment contract with the calibration's description (``ocr_vn.spec``);
    the rest records where the file came from.
    """
    deployed = None if calibration is None else CalibrationSpec(**calibration["deployed"])
    values: dict[str, Any] = {
        "spec": trained.spec.with_calibration(deployed).to_dict(),
        "bearings": BEARINGS,
        "net_config": trained.net.config,
        "checkpoint_sha256": trained.sha256,
        "train_config_sha256": train_config_sha256,
        "units": "state (px m, py m, theta rad) in the scan's frame; disturbance_bound (m/s, rad/s); "
        "lidar m; value m",
    }
    if calibration is not None:
        values["calibration_statistics"] = {
            name: [
                {"eps": row["eps"], "delta": row["delta"], "interval": row.get("interval")}
                for row in entry["levels"]
            ]
            for name, entry in calibration["statistics"].items()
        }
        values["calibration_data_manifest_sha256"] = calibration["data_manifest_sha256"]
    return values


def check_inputs(
    trained: TrainedNetwork, grids: Path, count: int, seed: int
) -> dict[str, dict[str, np.ndarray]]:
    """Random inputs over the trained ranges and real ones from the validation split, float32."""
    spec = trained.spec
    lidar = spec.lidar
    rng = np.random.default_rng(seed)
    radius = spec.query_radius
    random = {
        "state": np.column_stack(
            [rng.uniform(-radius, radius, (count, 2)), rng.uniform(-math.pi, math.pi, count)]
        ),
        "disturbance_bound": rng.uniform(spec.disturbance_lo, spec.disturbance_hi, (count, 2)),
        "lidar": rng.uniform(lidar.min_range, lidar.max_range, (count, lidar.num_rays)),
    }
    store = GridStore(Path(grids) / "val")
    sampler = PairSampler(
        store.spec.grid,
        store.spec.environments.robot_radius,
        SamplingSpec(
            origins_per_environment=4, states_per_origin=max(1, count // 4), rel_radius=radius, lidar=lidar
        ),
    )
    pairs = sampler.sample(GridCache(store, 1)[store.indices[0]], rng)
    validation = {"state": pairs.state, "disturbance_bound": pairs.disturbance_bound, "lidar": pairs.lidar}
    return {
        name: {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in batch.items()}
        for name, batch in (("random", random), ("validation", validation))
    }


def export(cfg: DictConfig) -> dict[str, Any]:
    """Exports, checks and writes the model; returns the metadata written."""
    settings = cfg.export
    trained = load_network(settings.checkpoint)
    calibration_path = Path(settings.calibration)
    calibration = None
    if calibration_path.is_file():
        calibration = json.loads(calibration_path.read_text())
        if "deployed" not in calibration or "spec" not in calibration:
            raise ValueError(
                f"{calibration_path} predates the deployment contract: run `make calibrate` again"
            )
        DeploymentSpec.from_dict(calibration["spec"], str(calibration_path)).require_match(
            trained.spec, str(calibration_path), f"the checkpoint {trained.path}"
        )
        if calibration.get("model_sha256") != trained.sha256:
            raise ValueError(
                f"{calibration_path} calibrates another checkpoint (sha256 "
                f"{str(calibration.get('model_sha256'))[:12]}..., {trained.path} is "
                f"{trained.sha256[:12]}...): run `make calibrate` again"
            )
    elif not settings.allow_uncalibrated:
        raise FileNotFoundError(
            f"no calibration at {calibration_path}: run `make calibrate`, or pass "
            f"export.allow_uncalibrated=true to export a file that the runtime only loads on request"
        )
    config_path = trained.path.with_name("train_config.yaml")
    metadata = deployment_metadata(
        trained, calibration, file_sha256(config_path) if config_path.is_file() else None
    )

    output = Path(settings.output)
    errors: dict[str, float] = {}

    def write(tmp: Path) -> None:
        export_onnx(trained.net, tmp, opset=settings.opset)
        model = onnx.load(str(tmp))
        model.producer_name = "ocr-filter"
        seal(model, metadata)
        onnx.save(model, str(tmp))
        inputs = check_inputs(trained, settings.grids, settings.check_points, cfg.seed)
        errors.update(check_export(tmp, trained.net, inputs, Tolerances(**settings.tolerances)))
        ValueFunction.load(tmp, allow_uncalibrated=calibration is None)  # the runtime accepts it

    atomic_write(output, write)
    for name, error in errors.items():
        log.info("check %-28s worst error %.2e", name, error)
    deployed = metadata["spec"]["calibration"]
    delta = (
        f"delta {deployed['delta']:.4f} m ({deployed['score']} score, eps {deployed['eps']:g})"
        if deployed
        else "UNCALIBRATED"
    )
    log.info("wrote %s (%.1f kB), %s", output, output.stat().st_size / 1e3, delta)
    return metadata


@hydra.main(version_base="1.3", config_path="../conf", config_name="export")
def main(cfg: DictConfig) -> None:
    export(cfg)


if __name__ == "__main__":
    main()
