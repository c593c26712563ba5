"""Loading the value network alone from a training checkpoint, without unpickling anything."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from ocr_vn.siren import OCRValueNetwork
from ocr_vn.spec import DeploymentSpec
from ocr_vn.utils import file_sha256


@dataclass(frozen=True)
class TrainedNetwork:
    """A trained value network with what its checkpoint says about its inputs.

    Attributes:
        net: the network, in eval mode on the CPU.
        spec: the deployment contract of the data it was trained on (uncalibrated).
        sha256: checksum of the checkpoint file.
        path: the checkpoint.
    """

    net: OCRValueNetwork
    spec: DeploymentSpec
    sha256: str
    path: Path


def load_network(path: Path | str) -> TrainedNetwork:
    """The network of an ``OCRVNModule`` checkpoint (``torch.load(..., weights_only=True)``).

    Raises:
        FileNotFoundError: no checkpoint at ``path`` (train first).
        ValueError: the file is not a checkpoint of ``OCRVNModule`` trained on a grid store.
        SpecError: the checkpoint predates the deployment contract or has another version.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}; run `make train` first")
    checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    missing = [k for k in ("net_config", "state_dict") if k not in checkpoint]
    if missing:
        raise ValueError(f"{path} is not an OCR-VN training checkpoint: it lacks {missing}")
    spec = DeploymentSpec.from_dict(checkpoint.get("deployment_spec"), str(path))
    net = OCRValueNetwork(**checkpoint["net_config"])
    state = {k.removeprefix("net."): v for k, v in checkpoint["state_dict"].items() if k.startswith("net.")}
    net.load_state_dict(state)
    return TrainedNetwork(net.eval(), spec, file_sha256(path), path)
