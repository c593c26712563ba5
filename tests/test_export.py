"""ONNX export of the calibrated network and the robot-side ValueFunction (docs/export.md)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from onnx import numpy_helper

from calibration.__main__ import calibrate
from export.__main__ import export
from export.checks import ExportCheckError, Tolerances, check_export, finite_difference_error
from export.graph import export_onnx
from ocr_vn.checkpoint import load_network
from ocr_vn.runtime import MetadataError, ValueFunction
from ocr_vn.runtime.value_function import encode_metadata, graph_checksum
from ocr_vn.siren import OCRValueNetwork
from ocr_vn.spec import SpecError, SpecMismatchError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exported(compose_config, smoke_artifacts: Path, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("export")
    calibrate(
        compose_config(
            "calibrate",
            ["experiment=smoke", f"paths.artifacts={smoke_artifacts}", f"calibration.output_dir={out}"],
        )
    )
    cfg = export_config(compose_config, smoke_artifacts, out, f"export.calibration={out}/calibration.json")
    return {
        "metadata": export(cfg),
        "path": out / "ocr_vn.onnx",
        "calibration": json.loads((out / "calibration.json").read_text()),
    }


def export_config(compose_config, artifacts: Path, out: Path, *overrides: str):
    return compose_config(
        "export",
        ["experiment=smoke", f"paths.artifacts={artifacts}", f"export.output={out}/ocr_vn.onnx", *overrides],
    )


def random_inputs(batch: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    state = np.column_stack([rng.uniform(-1, 1, (batch, 2)), rng.uniform(-np.pi, np.pi, batch)])
    return state, rng.uniform([0, 0], [1, 2], (batch, 2)), rng.uniform(0.2, 10, (batch, 100))


def test_metadata_travels_with_the_model(exported: dict, smoke_artifacts: Path) -> None:
    model = onnx.load(str(exported["path"]))
    assert all(not init.data_location for init in model.graph.initializer)  # no external data
    vf = ValueFunction.load(exported["path"])
    calibration = exported["calibration"]
    assert vf.delta == calibration["deployed"]["delta"]
    described = vf.spec.calibration
    assert (described.score, described.distribution, described.eps) == ("conditional", "uniform_free", 0.1)
    unsafe = calibration["statistics"]["conditional"]["num_points"]
    assert (described.num_points, described.beta, described.calib_radius) == (unsafe, 1e-12, 0.1)
    assert described.num_environments == 3
    conditional = calibration["statistics"]["conditional"]["levels"]
    assert described.levels == tuple((row["eps"], row["delta"]) for row in conditional if row["delta"])
    assert described.interval == tuple(conditional[0]["interval"])
    assert vf.metadata["calibration_statistics"]["paper"][1]["eps"] == 0.01
    assert (
        vf.metadata["calibration_statistics"]["paper"][1]["interval"]
        == (calibration["statistics"]["paper"]["levels"][1]["interval"])
    )
    lidar = vf.spec.lidar
    assert lidar.num_rays == 100 and (lidar.min_range, lidar.max_range) == (0.2, 10.0)
    assert lidar.mounting_offset == (0.0, 0.0)
    np.testing.assert_array_equal(vf.spec.control.lo, [0.0, -2.0])
    assert vf.spec.disturbance_hi == (1.0, 2.0)
    assert vf.spec.robot_radius == 0.3 and vf.spec.query_radius == 1.0
    # the contract round-trips: checkpoint -> ONNX metadata -> ValueFunction
    trained = load_network(smoke_artifacts / "model" / "best.ckpt")
    assert vf.spec.with_calibration(None) == trained.spec
    assert vf.metadata["checkpoint_sha256"] == load_network(smoke_artifacts / "model" / "best.ckpt").sha256
    assert len(vf.metadata["train_config_sha256"]) == 64


@pytest.mark.parametrize("batch", [1, 7, 1024])
def test_dynamic_batch_matches_torch(exported: dict, smoke_artifacts: Path, batch: int) -> None:
    vf = ValueFunction.load(exported["path"])
    net = load_network(smoke_artifacts / "model" / "best.ckpt").net
    state, dbar, lidar = random_inputs(batch, seed=batch)
    value, grad = vf(state, dbar, lidar)
    assert value.shape == (batch,) and grad.shape == (batch, 3)
    reference_value, reference_grad = net.value_and_grad_autograd(
        *(torch.tensor(a, dtype=torch.float32) for a in (state, dbar, lidar)), create_graph=False
    )
    np.testing.assert_allclose(value, reference_value.detach().numpy(), atol=1e-4)
    np.testing.assert_allclose(grad, reference_grad.numpy(), atol=1e-3)
    single_value, single_grad = vf(state[0], dbar[0], lidar[0])
    assert np.shape(single_value) == () and single_grad.shape == (3,)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s, d, r: (s[:, :2], d, r), r"state must have shape \(B, 3\)"),
        (lambda s, d, r: (s, d, r[:, :99]), r"lidar must have shape \(B, 100\)"),
        (lambda s, d, r: (s.astype(str), d, r), "real array"),
        (lambda s, d, r: (np.where(s > 0.5, np.nan, s), d, r), "NaN or infinite"),
        (lambda s, d, r: (s, d, np.where(r > 9, np.inf, r)), "NaN or infinite"),
        (
            lambda s, d, r: (s, d, np.where(r > 9, 12.0, r)),
            r"lidar reading 12.0 m lies outside \[0.2, 10.0\]",
        ),
        (lambda s, d, r: (s, d, np.where(r > 9, -1.0, r)), "lidar reading -1.0 m"),
        (lambda s, d, r: (s, d + np.array([0.0, 5.0]), r), "outside the trained range"),
        (lambda s, d, r: (s[:3], d, r), "disagree on the batch size"),
    ],
)
def test_malformed_inputs_are_rejected(exported: dict, change, message: str) -> None:
    vf = ValueFunction.load(exported["path"])
    with pytest.raises(ValueError, match=message):
        vf(*change(*random_inputs(8)))


def rewrite_metadata(source: Path, target: Path, edit) -> Path:
    model = onnx.load(str(source))
    entries = {p.key: p.value for p in model.metadata_props}
    del model.metadata_props[:]
    for key, value in edit(entries).items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(target))
    return target


def test_tampered_or_missing_metadata_is_refused(exported: dict, tmp_path: Path) -> None:
    tampered = rewrite_metadata(
        exported["path"], tmp_path / "tampered.onnx", lambda e: {**e, "ocr.delta": "-5.0"}
    )
    with pytest.raises(MetadataError, match="altered after export"):
        ValueFunction.load(tampered)
    bare = rewrite_metadata(exported["path"], tmp_path / "bare.onnx", lambda e: {})
    with pytest.raises(MetadataError, match="no OCR metadata"):
        ValueFunction.load(bare)


def changed_weight(source: Path, target: Path) -> Path:
    """``source`` with one weight of its first matrix moved by 1e-3, the metadata left as it was."""
    model = onnx.load(str(source))
    initializer = next(i for i in model.graph.initializer if len(i.dims) == 2)
    weights = numpy_helper.to_array(initializer).copy()
    weights.flat[0] += 1e-3
    initializer.CopyFrom(numpy_helper.from_array(weights, initializer.name))
    onnx.save(model, str(target))
    return target


def test_a_changed_weight_or_graph_is_refused(exported: dict, tmp_path: Path) -> None:
    with pytest.raises(MetadataError, match="graph or its weights do not match.*altered after export"):
        ValueFunction.load(changed_weight(exported["path"], tmp_path / "weight.onnx"))
    # another network's graph under this file's metadata (and so its delta)
    other = OCRValueNetwork(width=32, depth=2)
    export_onnx(other, tmp_path / "other.onnx")
    graft = onnx.load(str(tmp_path / "other.onnx"))
    graft.metadata_props.extend(onnx.load(str(exported["path"])).metadata_props)
    onnx.save(graft, str(tmp_path / "graft.onnx"))
    with pytest.raises(MetadataError, match="graph or its weights do not match"):
        ValueFunction.load(tmp_path / "graft.onnx")
    # the seal covers the model, not its metadata: a rewritten copy of the same entries loads
    same = rewrite_metadata(exported["path"], tmp_path / "same.onnx", lambda e: e)
    assert ValueFunction.load(same).delta == ValueFunction.load(exported["path"]).delta


def test_graph_checksum_reads_the_wire_format_as_onnx_writes_it(exported: dict) -> None:
    model = onnx.load(str(exported["path"]))
    sealed = model.SerializeToString()
    del model.metadata_props[:]
    assert graph_checksum(model.SerializeToString()) == graph_checksum(sealed)
    assert graph_checksum(sealed) == json.loads(
        next(p.value for p in onnx.load(str(exported["path"])).metadata_props if p.key == "ocr.graph_sha256")
    )
    model.graph.node[0].name += "x"  # a change anywhere outside the metadata changes it
    assert graph_checksum(model.SerializeToString()) != graph_checksum(sealed)
    with pytest.raises(MetadataError, match="not a valid ONNX file"):
        graph_checksum(sealed[:-7])


def test_files_and_checkpoints_without_a_contract_version_are_refused(
    exported: dict, smoke_artifacts: Path, tmp_path: Path
) -> None:
    def old_format(entries: dict) -> dict:
        values = {k[4:]: json.loads(v) for k, v in entries.items() if k != "ocr.metadata_sha256"}
        values["spec"].pop("version")
        return encode_metadata(values)  # a consistent checksum: the file is old, not altered

    old = rewrite_metadata(exported["path"], tmp_path / "old.onnx", old_format)
    with pytest.raises(MetadataError, match="no deployment contract version.*make calibrate export"):
        ValueFunction.load(old)

    def unsealed(entries: dict) -> dict:  # a file exported before the weights were sealed
        values = {k[4:]: json.loads(v) for k, v in entries.items() if k != "ocr.metadata_sha256"}
        del values["graph_sha256"]
        return encode_metadata(values)

    bare = rewrite_metadata(exported["path"], tmp_path / "unsealed.onnx", unsealed)
    with pytest.raises(MetadataError, match=r"lacks \['graph_sha256'\]"):
        ValueFunction.load(bare)
    checkpoint = torch.load(smoke_artifacts / "model" / "best.ckpt", weights_only=True)
    del checkpoint["deployment_spec"]
    torch.save(checkpoint, tmp_path / "old.ckpt")
    with pytest.raises(SpecError, match="no deployment contract version.*make train"):
        load_network(tmp_path / "old.ckpt")


def test_a_calibration_of_another_contract_is_refused_naming_the_field(
    compose_config, exported: dict, smoke_artifacts: Path, tmp_path: Path
) -> None:
    changed = json.loads(json.dumps(exported["calibration"]))
    changed["spec"]["robot_radius"] = 0.25
    (tmp_path / "calibration.json").write_text(json.dumps(changed))
    cfg = export_config(
        compose_config, smoke_artifacts, tmp_path, f"export.calibration={tmp_path}/calibration.json"
    )
    with pytest.raises(SpecMismatchError, match=r"robot_radius: 0.25 != 0.3"):
        export(cfg)


def test_uncalibrated_export_loads_only_on_request(
    compose_config, smoke_artifacts: Path, tmp_path: Path
) -> None:
    missing = f"export.calibration={tmp_path}/none.json"
    with pytest.raises(FileNotFoundError, match="allow_uncalibrated=true"):
        export(export_config(compose_config, smoke_artifacts, tmp_path, missing))
    export(
        export_config(compose_config, smoke_artifacts, tmp_path, missing, "export.allow_uncalibrated=true")
    )
    with pytest.raises(MetadataError, match="not calibrated"):
        ValueFunction.load(tmp_path / "ocr_vn.onnx")
    vf = ValueFunction.load(tmp_path / "ocr_vn.onnx", allow_uncalibrated=True)
    assert vf.delta is None and vf.spec.calibration is None


def test_calibration_of_another_checkpoint_is_refused(
    compose_config, exported: dict, smoke_artifacts: Path, tmp_path: Path
) -> None:
    stale = {**exported["calibration"], "model_sha256": "0" * 64}
    (tmp_path / "calibration.json").write_text(json.dumps(stale))
    with pytest.raises(ValueError, match="calibrates another checkpoint"):
        export(
            export_config(
                compose_config, smoke_artifacts, tmp_path, f"export.calibration={tmp_path}/calibration.json"
            )
        )


def test_a_failing_self_check_writes_nothing(
    compose_config, exported: dict, smoke_artifacts: Path, tmp_path: Path
) -> None:
    cfg = export_config(
        compose_config,
        smoke_artifacts,
        tmp_path,
        f"export.calibration={exported['path'].parent}/calibration.json",
        "export.tolerances.value=0.0",
    )
    with pytest.raises(ExportCheckError, match="disagree"):
        export(cfg)
    assert list(tmp_path.iterdir()) == []


def test_runtime_imports_without_torch_jax_or_mujoco(exported: dict) -> None:
    script = (
        "import sys\n"
        "for name in ('torch', 'jax', 'mujoco', 'lightning', 'hydra', 'onnx', 'google.protobuf'):\n"
        "    sys.modules[name] = None\n"
        "import numpy as np\n"
        "from ocr_vn.runtime import ValueFunction\n"
        f"vf = ValueFunction.load({str(exported['path'])!r})\n"
        "value, grad = vf(np.zeros(3), np.zeros(2), np.full(100, 5.0))\n"
        "print(float(value), grad.shape, vf.delta)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert "(3,)" in result.stdout


@pytest.mark.parametrize("deficit_horizon", [0.0, 2.0])
def test_the_clearance_prior_exports_and_passes_every_self_check(
    tmp_path: Path, deficit_horizon: float
) -> None:
    torch.manual_seed(0)
    net = OCRValueNetwork(
        width=32, depth=2, clearance_prior=True, mounting_offset=(0.1, 0.0), deficit_horizon=deficit_horizon
    ).eval()
    export_onnx(net, tmp_path / "prior.onnx")
    state, dbar, lidar = random_inputs(256, seed=4)
    lidar[:, 30:50] = 10.0  # misses split the scan's polyline
    names = ("state", "disturbance_bound", "lidar")
    batch = {k: v.astype(np.float32) for k, v in zip(names, (state, dbar, lidar), strict=True)}
    errors = check_export(tmp_path / "prior.onnx", net, {"random": batch}, Tolerances())
    assert errors["random/value"] < 1e-4 and errors["random/finite_difference"] < 2e-2


def test_the_finite_difference_check_takes_kinks_and_sharp_curvature_and_refuses_a_wrong_gradient() -> None:
    step = 2e-4

    def differences(f, x):
        return f(x), f(x + step), f(x - step)

    x = np.array([1e-4, -5e-5, 0.5])  # within a step of the kink at 0, and far from it
    kink = differences(np.abs, x)
    assert np.all(finite_difference_error(*kink, np.sign(x), step) < 1e-6)
    assert np.all(finite_difference_error(*kink, -np.sign(x), step) > 2e-2)
    # the distance to a point 1 mm off the axis: its curvature is 1 / (1 mm) where it passes closest
    x = np.array([0.0, 2e-4, 0.5])
    curve = differences(lambda t: np.hypot(t, 1e-3), x)
    exact = x / np.hypot(x, 1e-3)
    assert np.all(finite_difference_error(*curve, exact, step) < 1e-2)
    forward, backward = (curve[1] - curve[0]) / step, (curve[0] - curve[2]) / step
    one_sided = np.minimum(np.abs(forward - exact), np.abs(backward - exact)) / (1 + np.abs(exact))
    assert one_sided[0] > 2e-2  # what the one-sided differences alone refused
    assert np.all(finite_difference_error(*curve, exact + 0.5, step) > 2e-2)
