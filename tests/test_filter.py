"""The safety filter end to end with a real exported model (SPEC section 9)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from data.datamodule import GridPairDataModule
from export.graph import export_onnx
from ocr_vn.runtime import MODES, DisturbanceEstimator, SafetyFilter, ValueFunction
from ocr_vn.runtime.value_function import encode_metadata
from ocr_vn.siren import OCRValueNetwork, network_kwargs
from ocr_vn.spec import CalibrationSpec, DeploymentSpec


def export_with_delta(net: OCRValueNetwork, spec: DeploymentSpec, delta: float, path: Path) -> Path:
    export_onnx(net, path)
    model = onnx.load(str(path))
    calibration = CalibrationSpec("paper", "uniform_free", 1, 1e-12, 0.01, delta, 0.1, ((0.01, delta),))
    values = {
        "spec": spec.with_calibration(calibration).to_dict(),
        "checkpoint_sha256": "test",
        "train_config_sha256": None,
    }
    for key, value in encode_metadata(values).items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(path))
    return path


@dataclass(frozen=True)
class Case:
    """One query: x_r (3,), the scan (100,) and the disturbance bound (2,) from real validation pairs."""

    state: np.ndarray
    scan: np.ndarray
    bound: np.ndarray
    true_value: float


@pytest.fixture(scope="module")
def fitted(pair_grids: Path, tmp_path_factory) -> tuple[ValueFunction, Case, Case]:
    """A small network fitted for a few seconds on the smoke store and exported, with the safest and
    the least safe of a set of validation pairs, and delta halfway between their predicted values."""
    dm = GridPairDataModule(
        pair_grids, environments_per_batch=2, states_per_origin=50, train_batches_per_epoch=300
    )
    dm.setup("fit")
    torch.manual_seed(0)
    net = OCRValueNetwork(width=64, depth=2, omega_0=10.0, **network_kwargs(dm.deployment_spec))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    for batch in dm.train_dataloader():
        optimizer.zero_grad()
        value, grad = net.value_and_grad(batch["state"], batch["disturbance_bound"], batch["lidar"])
        ((value - batch["value"]).pow(2).mean() + (grad - batch["grad"]).pow(2).sum(-1).mean()).backward()
        optimizer.step()
    pairs = next(iter(dm.val_dataloader()))
    cases = [
        Case(
            pairs["state"][i].numpy(),
            pairs["lidar"][i].numpy(),
            pairs["disturbance_bound"][i].numpy(),
            float(pairs["value"][i]),
        )
        for i in (int(pairs["value"].argmax()), int(pairs["value"].argmin()))
    ]
    with torch.no_grad():
        predicted = [
            net(*(torch.tensor(x[None]) for x in (case.state, case.bound, case.scan))).item()
            for case in cases
        ]
    assert cases[0].true_value > cases[1].true_value + 1.0
    assert predicted[0] > predicted[1] + 0.3, (
        f"the fitted network must rank the pairs as the grid does: {predicted}"
    )
    path = tmp_path_factory.mktemp("filter") / "model.onnx"
    vf = ValueFunction.load(export_with_delta(net, dm.deployment_spec, sum(predicted) / 2, path))
    return vf, cases[0], cases[1]


def test_passes_the_nominal_far_from_obstacles_and_intervenes_near_them(fitted) -> None:
    value_function, far, near = fitted
    safety = SafetyFilter(value_function, mode="ocr_no_de")
    nominal = np.array([1.5, 0.3])
    twist, record = safety(nominal, far.state, far.scan)
    assert not record.active and record.value > record.delta
    np.testing.assert_array_equal(twist, nominal)
    twist, record = safety(nominal, near.state, near.scan)
    assert record.active and record.value <= record.delta
    assert not np.allclose(twist, nominal)
    assert np.all(twist >= value_function.spec.control.lo) and np.all(twist <= value_function.spec.control.hi)
    _, grad = value_function(near.state, record.bound, near.scan)
    # the QP's constraint holds at the returned twist, up to the slack
    theta = near.state[2]
    a = np.array([grad[0] * np.cos(theta) + grad[1] * np.sin(theta), grad[2]])
    c = record.bound[0] * np.hypot(grad[0], grad[1]) + record.bound[1] * abs(grad[2])
    assert a @ twist + record.slack >= c - 1e-6
    assert a @ twist > a @ nominal  # it turned the twist towards safety
    assert safety.faults.interventions == 1 and safety.faults.steps == 2


def test_ablation_modes(fitted) -> None:
    value_function, far, _ = fitted
    no_calibration = SafetyFilter(value_function, mode="ocr_no_cal")
    assert no_calibration.delta == 0.0
    no_estimator = SafetyFilter(value_function, mode="ocr_no_de")
    _, record = no_estimator(np.array([1.0, 0.0]), far.state, far.scan)
    np.testing.assert_array_equal(record.bound, [0.0, 0.0])
    # without an estimator, the full filter assumes the largest disturbance it was trained on
    _, record = SafetyFilter(value_function)(np.array([1.0, 0.0]), far.state, far.scan)
    np.testing.assert_array_equal(record.bound, value_function.spec.disturbance_hi)
    with pytest.raises(ValueError, match=r"available modes: \('ocr', 'ocr_no_de', 'ocr_no_cal'\)"):
        SafetyFilter(value_function, mode="cbf")
    assert MODES == ("ocr", "ocr_no_de", "ocr_no_cal")


def test_the_estimator_feeds_the_bound(fitted) -> None:
    value_function, far, _ = fitted
    estimator = DisturbanceEstimator(
        0.02, value_function.spec.disturbance_lo, value_function.spec.disturbance_hi
    )
    safety = SafetyFilter(value_function, estimator=estimator)
    pose, twist = np.zeros(3), None
    for _ in range(estimator.k + estimator.phi + 1):
        twist, record = safety(np.array([1.0, 0.0]), far.state, far.scan, pose=pose, applied_twist=twist)
        pose = pose + 0.02 * np.array([twist[0] * np.cos(pose[2]), twist[0] * np.sin(pose[2]), twist[1]])
    np.testing.assert_allclose(record.bound, [0.0, 0.0], atol=1e-9)  # an undisturbed robot


def test_sensor_faults_make_it_cautious_and_never_crash(fitted) -> None:
    value_function, far, _ = fitted
    safety = SafetyFilter(value_function, mode="ocr_no_de", max_scan_age=0.3)
    faulty = far.scan.copy()
    faulty[40:60] = np.nan
    faulty[60] = -1.0
    faulty[61] = np.inf
    cleaned, count = safety.clean_scan(faulty)
    assert count == 22 and np.all(cleaned[40:62] == 0.2)
    _, record = safety(np.array([2.0, 0.0]), far.state, faulty)
    assert record.faulty_rays == 22
    # a scan it cannot trust reads as obstacles at the minimum range all round: the filter steps in
    _, record = safety(np.array([2.0, 0.0]), far.state, far.scan[:90])
    assert record.active and safety.faults.wrong_length_scans == 1
    _, record = safety(np.array([2.0, 0.0]), far.state, far.scan, scan_age=1.0)
    assert record.active and safety.faults.stale_scans == 1
    assert safety.faults.bad_readings == 2 * 22  # clean_scan above, then the step
    with pytest.raises(ValueError, match="expected nominal"):
        safety(np.zeros(3), far.state, far.scan)


def test_front_cone_ignores_what_is_behind(fitted) -> None:
    value_function, far, near = fitted
    safety = SafetyFilter(value_function, front_cone=np.pi / 2)
    cleaned, _ = safety.clean_scan(near.scan)
    bearings = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    front = np.abs(bearings) <= np.pi / 4
    np.testing.assert_array_equal(cleaned[front], np.clip(near.scan[front], 0.2, 10.0))
    np.testing.assert_array_equal(cleaned[~front], 10.0)
