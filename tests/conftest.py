"""Shared fixtures: Hydra configs composed from the repository's conf/."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


@pytest.fixture(scope="session")
def compose_config() -> Callable[..., DictConfig]:
    """compose_config(name, overrides) -> the stage's config, as Hydra would build it."""

    def _compose(name: str, overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name=name, overrides=list(overrides))

    return _compose


@pytest.fixture(scope="session")
def pair_grids(tmp_path_factory, compose_config) -> Path:
    """A smoke grid store with 8 train and 3 val environments; returns its ``grids`` root."""
    from data.generate import generate

    artifacts = tmp_path_factory.mktemp("pair_store")
    generate(
        compose_config(
            "generate", ["experiment=smoke", f"paths.artifacts={artifacts}", "num_train=8", "num_val=3"]
        )
    )
    return artifacts / "grids"


@pytest.fixture(scope="session")
def smoke_artifacts(pair_grids: Path, compose_config, tmp_path_factory) -> Path:
    """``pair_grids``'s artifacts folder with a smoke model trained on it (``model/best.ckpt``)."""
    from train import train

    artifacts = pair_grids.parent
    run = tmp_path_factory.mktemp("smoke_run")
    overrides = ["experiment=smoke", f"paths.artifacts={artifacts}", f"paths.output_dir={run}", "logger=csv"]
    train(compose_config("train", overrides))
    return artifacts


@pytest.fixture(scope="session")
def exported_smoke(compose_config, smoke_artifacts: Path) -> Path:
    """``smoke_artifacts`` calibrated and exported: ``export/ocr_vn.onnx`` beside ``model/best.ckpt``."""
    from calibration.__main__ import calibrate
    from export.__main__ import export

    if not (smoke_artifacts / "export" / "ocr_vn.onnx").is_file():
        calibrate(compose_config("calibrate", ["experiment=smoke", f"paths.artifacts={smoke_artifacts}"]))
        export(compose_config("export", ["experiment=smoke", f"paths.artifacts={smoke_artifacts}"]))
    return smoke_artifacts


@pytest.fixture(scope="session")
def smoke_model(exported_smoke: Path) -> Path:
    """The exported smoke model: ``exported_smoke``'s ``export/ocr_vn.onnx``."""
    return exported_smoke / "export" / "ocr_vn.onnx"
