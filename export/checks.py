"""Self-checks of an exported file against the torch network (docs/export.md).

An export that fails any of them is not written: ONNX's checker; ONNX Runtime versus torch on
random and on real validation inputs; the exported gradient versus finite differences of the
exported value (``finite_difference_error``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from ocr_vn.siren import OCRValueNetwork


@dataclass(frozen=True)
class Tolerances:
    """Absolute tolerances: value (m), grad (m per unit of x_r), and grad versus finite differences."""

    value: float = 1e-4
    grad: float = 1e-3
    finite_difference: float = 2e-2
    step: float = 2e-4


class ExportCheckError(RuntimeError):
    """An exported graph that disagrees with the network it came from."""


def run_session(
    session: ort.InferenceSession, inputs: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    value, grad = session.run(["value", "grad"], inputs)
    return value, grad


def finite_difference_error(
    value: np.ndarray, plus: np.ndarray, minus: np.ndarray, grad: np.ndarray, step: float
) -> np.ndarray:
    """Per input, how far ``grad`` lies from the value's finite differences along one axis: the
    smallest of its distances to the forward, the backward and the central difference, relative to
    1 + |grad|. The value is piecewise smooth. Near a kink (the clearance prior's minimum over the
    scan's segments) the gradient agrees with the one-sided difference that does not cross it; where
    the value curves sharply (the distance to the scan's polyline next to a vertex, whose curvature is
    1 / distance) the one-sided differences straddle the gradient and the central one meets it. A
    wrong gradient is far from all three.

    Args:
        value, plus, minus: (B,) the value at x_r, at x_r + step and at x_r - step along the axis.
        grad: (B,) the exported gradient along the axis.
    """
    forward, backward, central = (plus - value) / step, (value - minus) / step, (plus - minus) / (2 * step)
    distance = np.minimum.reduce([np.abs(d - grad) for d in (forward, backward, central)])
    return distance / (1 + np.abs(grad))


def check_export(
    path: Path, net: OCRValueNetwork, inputs: dict[str, dict[str, np.ndarray]], tolerances: Tolerances
) -> dict[str, float]:
    """Runs every check on the file at ``path``; returns the worst errors seen.

    Args:
        inputs: named input sets ({"random": {...}, "validation": {...}}), float32 arrays keyed
            state (B, 3), disturbance_bound (B, 2), lidar (B, num_rays).

    Raises:
        ExportCheckError: naming the check, the input set and the error.
    """
    model = onnx.load(str(path))
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as err:
        raise ExportCheckError(f"ONNX checker: {err}") from err
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    worst = {}
    for name, batch in inputs.items():
        value, grad = run_session(session, batch)
        tensors = [torch.from_numpy(batch[k]) for k in ("state", "disturbance_bound", "lidar")]
        with torch.no_grad():
            reference_value, reference_grad = (t.numpy() for t in net.value_and_grad(*tensors))
        errors = {
            f"{name}/value": float(np.max(np.abs(value - reference_value))),
            f"{name}/grad": float(np.max(np.abs(grad - reference_grad))),
        }
        if errors[f"{name}/value"] > tolerances.value or errors[f"{name}/grad"] > tolerances.grad:
            raise ExportCheckError(f"ONNX Runtime and torch disagree on the {name} inputs: {errors}")
        error = np.empty_like(grad)
        for axis in range(3):
            plus, minus = dict(batch), dict(batch)
            plus["state"] = batch["state"].copy()
            minus["state"] = batch["state"].copy()
            plus["state"][:, axis] += tolerances.step
            minus["state"][:, axis] -= tolerances.step
            error[:, axis] = finite_difference_error(
                value, run_session(session, plus)[0], run_session(session, minus)[0], grad[:, axis],
                tolerances.step,
            )  # fmt: skip
        errors[f"{name}/finite_difference"] = float(np.max(error))
        if errors[f"{name}/finite_difference"] > tolerances.finite_difference:
            raise ExportCheckError(
                f"the grad output disagrees with finite differences of the value on {name} inputs: {errors}"
            )
        worst.update(errors)
    return worst
