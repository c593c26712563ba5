"""The exported graph: (state, disturbance_bound, lidar) -> (value, grad), and its ONNX export.

The gradient comes from the network's explicit chain rule through the sine layers
(``OCRValueNetwork.value_and_grad``): plain matmuls, sines and cosines, which both ONNX
exporters take cleanly, unlike graphs that call ``torch.autograd.grad``.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import onnx
import torch
from torch import nn

from ocr_vn.runtime.value_function import INPUTS, OUTPUTS, SEAL, encode_metadata, graph_checksum
from ocr_vn.siren import OCRValueNetwork
from ocr_vn.spec import CalibrationSpec, DeploymentSpec

OPSET = 17


class ValueAndGradient(nn.Module):
    """V (B,) in m and dV/dx_r (B, 3) of ``net``, the module that is exported."""

    def __init__(self, net: OCRValueNetwork):
        super().__init__()
        self.net = net

    def forward(
        self, state: torch.Tensor, disturbance_bound: torch.Tensor, lidar: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net.value_and_grad(state, disturbance_bound, lidar)


def export_onnx(net: OCRValueNetwork, path: Path, opset: int = OPSET) -> None:
    """Writes ``net`` as ONNX with a dynamic batch axis, weights embedded in the file."""
    example = (torch.zeros(2, 3), torch.zeros(2, 2), torch.full((2, net.num_rays), 1.0))
    batch = {name: {0: "batch"} for name in (*INPUTS, *OUTPUTS)}
    with warnings.catch_warnings():
        # the TorchScript-based exporter warns that it is deprecated and that the input checks
        # trace as constants; it needs no extra packages, and the shapes are fixed but the batch
        warnings.simplefilter("ignore")
        torch.onnx.export(
            ValueAndGradient(net.eval()),
            example,
            str(path),
            input_names=list(INPUTS),
            output_names=list(OUTPUTS),
            dynamic_axes=batch,
            opset_version=opset,
            dynamo=False,
            external_data=False,
        )


def seal(model: onnx.ModelProto, values: dict[str, Any]) -> None:
    """Adds the OCR metadata ``values`` to ``model`` with the seal of its graph and weights.

    The seal is taken over the model as it is now, so set every other field first.
    """
    if len(model.metadata_props):
        raise ValueError("seal a model without metadata properties: it already has some")
    sealed = {**values, SEAL: graph_checksum(model.SerializeToString())}
    for key, value in encode_metadata(sealed).items():
        model.metadata_props.add(key=key, value=value)


def export_at_level(
    net: OCRValueNetwork, spec: DeploymentSpec, delta: float, path: Path, source: str
) -> Path:
    """Writes ``net`` with the metadata the runtime needs, its level set to ``delta`` (m) by fiat.

    For benchmarks and tests that deploy a network without a calibration run; ``source`` says where
    the weights came from (recorded as the checkpoint's checksum). ``python -m export`` is the way
    to deploy a trained network.
    """
    export_onnx(net, path)
    model = onnx.load(str(path))
    calibration = CalibrationSpec("paper", "by fiat", 1, 1e-12, 0.01, delta, 0.1, ((0.01, delta),))
    values = {
        "spec": spec.with_calibration(calibration).to_dict(),
        "checkpoint_sha256": source,
        "train_config_sha256": None,
    }
    seal(model, values)
    onnx.save(model, str(path))
    return path
