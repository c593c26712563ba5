"""The exported graph: (state, disturbance_bound, lidar) -> (value, grad), and its ONNX export.

The gradient comes from the network's explicit chain rule through the sine layers
(``OCRValueNetwork.value_and_grad``): plain matmuls, sines and cosines, which both ONNX
exporters take cleanly, unlike graphs that call ``torch.autograd.grad``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch import nn

from ocr_vn.runtime.value_function import INPUTS, OUTPUTS
from ocr_vn.siren import OCRValueNetwork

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
