"""The deployed value network on the robot: ONNX Runtime, numpy, and the metadata that travels with it.

``ValueFunction.load(path)`` opens an exported ``ocr_vn.onnx`` (docs/export.md), checks its
metadata (present, untampered, of this contract's version, calibrated unless asked otherwise)
and its graph and weights against the seal the metadata carries, and evaluates V and dV/dx_r on
validated inputs in physical units. The metadata's ``spec`` entry is the deployment contract
(``ocr_vn.spec.DeploymentSpec``).

The seal (``ocr.graph_sha256``) is the SHA-256 of every top-level field of the serialized ONNX
model but its metadata properties: the graph (nodes and initializers, so every weight), the
opset, the IR version and the producer. It is read from the wire format directly (a few lines
below), so the runtime needs neither the ``onnx`` package nor protobuf. It is a checksum, not a
signature: it catches a file altered or mixed up after export, not a forger who recomputes it.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from ocr_vn.spec import DeploymentSpec, SpecError

INPUTS = ("state", "disturbance_bound", "lidar")
OUTPUTS = ("value", "grad")
METADATA_PREFIX = "ocr."
CHECKSUM_KEY = "ocr.metadata_sha256"
SEAL = "graph_sha256"  # the metadata entry (ocr.graph_sha256) that seals the graph and weights
REQUIRED = ("spec", "checkpoint_sha256", "train_config_sha256", SEAL)
METADATA_FIELD = 14  # ModelProto.metadata_props, the one top-level field the seal leaves out


class MetadataError(ValueError):
    """An ONNX file whose OCR metadata is missing, malformed, tampered with or uncalibrated."""


def metadata_checksum(entries: dict[str, str]) -> str:
    """SHA-256 over the sorted ``ocr.*`` entries other than the checksum itself."""
    payload = json.dumps({k: v for k, v in sorted(entries.items()) if k != CHECKSUM_KEY}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    """The protobuf varint at ``data[pos:]`` and the position after it."""
    value = shift = 0
    while pos < len(data) and shift < 64:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
    raise MetadataError(f"the model is not a valid ONNX file: a malformed field at byte {pos}")


def graph_checksum(model: bytes) -> str:
    """SHA-256 over the serialized ONNX model's top-level fields, in file order, except its
    metadata properties (field 14): the graph with every weight, the opset and the rest.

    Raises:
        MetadataError: the bytes are not a protobuf message.
    """
    digest = hashlib.sha256()
    pos = 0
    while pos < len(model):
        start = pos
        tag, pos = _varint(model, pos)
        wire = tag & 7
        if wire == 0:
            _, pos = _varint(model, pos)
        elif wire == 2:
            length, pos = _varint(model, pos)
            pos += length
        elif wire in (1, 5):
            pos += 8 if wire == 1 else 4
        else:
            raise MetadataError(f"the model is not a valid ONNX file: wire type {wire} at byte {start}")
        if pos > len(model):
            raise MetadataError(f"the model is not a valid ONNX file: truncated at byte {start}")
        if tag >> 3 != METADATA_FIELD:
            digest.update(model[start:pos])
    return digest.hexdigest()


def encode_metadata(values: dict[str, Any]) -> dict[str, str]:
    """ONNX metadata properties (string to string, JSON values) with their checksum."""
    entries = {f"{METADATA_PREFIX}{k}": json.dumps(v, sort_keys=True) for k, v in values.items()}
    entries[CHECKSUM_KEY] = metadata_checksum(entries)
    return entries


def decode_metadata(entries: dict[str, str], allow_uncalibrated: bool = False) -> dict[str, Any]:
    """The metadata values of an exported file, verified.

    Raises:
        MetadataError: naming what is missing, malformed or altered.
    """
    ours = {k: v for k, v in entries.items() if k.startswith(METADATA_PREFIX)}
    if CHECKSUM_KEY not in ours:
        raise MetadataError(
            "the model has no OCR metadata (ocr.metadata_sha256 missing): export it with `make export`"
        )
    if metadata_checksum(ours) != ours[CHECKSUM_KEY]:
        raise MetadataError(
            "the model's OCR metadata does not match its checksum: it was altered after export"
        )
    try:
        values = {k[len(METADATA_PREFIX) :]: json.loads(v) for k, v in ours.items() if k != CHECKSUM_KEY}
    except json.JSONDecodeError as err:
        raise MetadataError(f"the model's OCR metadata is not valid JSON: {err}") from err
    missing = [k for k in REQUIRED if k not in values]
    if missing:
        raise MetadataError(
            f"the model's OCR metadata lacks {missing}: it predates this runtime's contract; "
            "rerun `make calibrate export` (or `make train` for a checkpoint without a contract)"
        )
    try:
        spec = DeploymentSpec.from_dict(values["spec"], "the model's OCR metadata")
    except SpecError as err:
        raise MetadataError(str(err)) from err
    if spec.calibration is None and not allow_uncalibrated:
        raise MetadataError(
            "the model is not calibrated (no delta); calibrate and export again, or load it with "
            "allow_uncalibrated=True to run it without a calibrated margin"
        )
    return values


class ValueFunction:
    """V_psi and dV/dx_r of an exported model, with its deployment metadata.

    Use ``ValueFunction.load(path)``. Attributes: ``spec`` (the deployment contract: LiDAR,
    control box, trained disturbance ranges, robot radius, query region, calibration), ``delta``
    (m, None when uncalibrated), ``metadata`` (every entry, checksums included).

    A single query (the control loop's case) runs one row through ONNX Runtime's I/O binding on
    preallocated float32 buffers, so it allocates nothing but its outputs' copies; one object is
    therefore not to be called from two threads at once (give each thread its own).

    ``batch_invariant`` (off on the robot) makes a row's V and gradient the same bits alone, in
    any batch and at any position in it, by padding every call to whole SIMD packets (``packet``):
    the simulator's setting, so that an episode replayed alone reproduces the one the lockstep
    benchmark ran in a batch. It costs a lone query the packet's rows (4 on an AVX2 CPU).
    """

    def __init__(
        self, session: ort.InferenceSession, metadata: dict[str, Any], batch_invariant: bool = False
    ):
        self._session = session
        self.metadata = metadata
        self.spec = DeploymentSpec.from_dict(metadata["spec"], "the model's OCR metadata")
        self.delta: float | None = self.spec.delta
        self._bound_lo = np.asarray(self.spec.disturbance_lo)
        self._bound_hi = np.asarray(self.spec.disturbance_hi)
        self.batch_invariant = batch_invariant
        # rows per call: a whole packet (None: no call size is invariant, a call per row); 1 without
        self.packet = self._probe_packet() if batch_invariant else 1
        rows = self.packet or 1
        widths = (3, 2, self.spec.lidar.num_rays)
        self._inputs = tuple(np.zeros((rows, width), dtype=np.float32) for width in widths)
        self._outputs = (np.zeros(rows, dtype=np.float32), np.zeros((rows, 3), dtype=np.float32))
        self._binding = session.io_binding()
        for name, buffer in zip(INPUTS, self._inputs, strict=True):
            self._binding.bind_ortvalue_input(name, ort.OrtValue.ortvalue_from_numpy(buffer))
        for name, buffer in zip(OUTPUTS, self._outputs, strict=True):
            self._binding.bind_ortvalue_output(name, ort.OrtValue.ortvalue_from_numpy(buffer))
        # the fast path's range checks, in float32 as the general path makes them
        lidar = self.spec.lidar
        self._lidar_range = (np.float32(lidar.min_range - 1e-6), np.float32(lidar.max_range + 1e-6))
        self._bound_range = (
            (self._bound_lo - 1e-6).astype(np.float32).tolist(),
            (self._bound_hi + 1e-6).astype(np.float32).tolist(),
        )

    @classmethod
    def load(
        cls,
        path: Path | str,
        allow_uncalibrated: bool = False,
        threads: int = 1,
        batch_invariant: bool = False,
    ) -> ValueFunction:
        """Opens an exported model on the CPU with ``threads`` intra-op threads (``batch_invariant``:
        see the class).

        The session is built from the very bytes whose seal was checked.

        Raises:
            FileNotFoundError: no file at ``path``.
            MetadataError: missing, altered or uncalibrated metadata (see ``decode_metadata``), or
                a graph or weights that do not match the metadata's seal.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no exported model at {path}; run `make export`")
        model = path.read_bytes()
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        session = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])
        names = ([i.name for i in session.get_inputs()], [o.name for o in session.get_outputs()])
        if names != (list(INPUTS), list(OUTPUTS)):
            raise MetadataError(
                f"{path} has inputs {names[0]} and outputs {names[1]}, expected {INPUTS} -> {OUTPUTS}"
            )
        metadata = decode_metadata(session.get_modelmeta().custom_metadata_map, allow_uncalibrated)
        if graph_checksum(model) != metadata[SEAL]:
            raise MetadataError(
                f"{path}: the graph or its weights do not match the checksum sealed in the metadata "
                f"({METADATA_PREFIX}{SEAL}): the model was altered after export; export it again"
            )
        return cls(session, metadata, batch_invariant)

    def __call__(
        self, state: np.ndarray, disturbance_bound: np.ndarray, lidar: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """V (B,) in m and dV/dx_r (B, 3) for state (B, 3), disturbance_bound (B, 2), lidar (B, num_rays).

        Inputs are in physical units (m, rad, m/s, rad/s, m). A single query may drop the batch
        axis; the outputs then drop it too.

        Raises:
            ValueError: wrong shapes or dtypes, non-finite values, a disturbance bound outside the
                trained range, or LiDAR readings outside [min_range, max_range].
        """
        single = np.ndim(state) == 1
        if single and self._bound_single(state, disturbance_bound, lidar):
            self._session.run_with_iobinding(self._binding)
            value, grad = self._outputs
            return value[0], grad[0].copy()
        widths = (3, 2, self.spec.lidar.num_rays)
        arrays = [
            _validated(name, value, width)
            for name, value, width in zip(INPUTS, (state, disturbance_bound, lidar), widths, strict=True)
        ]
        batch = {a.shape[0] for a in arrays}
        if len(batch) != 1:
            raise ValueError(f"inputs disagree on the batch size: {[a.shape for a in arrays]}")
        dbar, scan = arrays[1], arrays[2]
        outside = np.any((dbar < self._bound_lo - 1e-6) | (dbar > self._bound_hi + 1e-6), axis=1)
        if outside.any():
            raise ValueError(
                f"disturbance_bound {dbar[outside][0].tolist()} lies outside the trained range "
                f"[{list(self.spec.disturbance_lo)}, {list(self.spec.disturbance_hi)}]; clip it first"
            )
        lidar = self.spec.lidar
        out_of_range = (scan < lidar.min_range - 1e-6) | (scan > lidar.max_range + 1e-6)
        if out_of_range.any():
            raise ValueError(
                f"lidar reading {scan[out_of_range][0]} m lies outside [{lidar.min_range}, "
                f"{lidar.max_range}] m; clip misses to max_range and treat faults before querying"
            )
        if self.packet is None:  # no batch size is invariant here: a call per row
            rows = [self._run(*(a[i : i + 1] for a in arrays)) for i in range(len(state))]
            value = np.concatenate([v for v, _ in rows]) if rows else np.zeros(0, dtype=np.float32)
            grad = np.concatenate([g for _, g in rows]) if rows else np.zeros((0, 3), dtype=np.float32)
        else:
            value, grad = self._run(*arrays)
        return (value[0], grad[0]) if single else (value, grad)

    def _run(self, *arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One ONNX Runtime run on float32 rows (B, width) each, padded with zero rows to whole packets
        (a packet of 1 row without ``batch_invariant``)."""
        count = len(arrays[0])
        short = -count % (self.packet or 1)
        if short:
            arrays = tuple(np.concatenate([a, np.zeros((short, a.shape[1]), np.float32)]) for a in arrays)
        value, grad = self._infer(arrays)
        return value[:count], grad[:count]

    def _infer(self, arrays: tuple[np.ndarray, ...] | list[np.ndarray]) -> list[np.ndarray]:
        """The session's (value, grad) for float32 input arrays in ``INPUTS`` order, as given."""
        return self._session.run(list(OUTPUTS), dict(zip(INPUTS, arrays, strict=True)))

    def _probe_packet(self) -> int | None:
        """The rows per SIMD packet of ONNX Runtime's element-wise kernels on this CPU, None when
        no call size makes a row's outputs independent of its call.

        Those kernels (the SIREN head's softplus) round a row in a whole packet differently, by up
        to one float32 ulp, from the scalar loop that a call's last rows, those short of a packet,
        take (on a quarter of the rows, the gradient never). A call of whole packets takes the
        vectorised path throughout, so ``_run`` pads every call to whole packets. Found once: the
        smallest of 1, 2, 4, 8, 16 rows for which calls of one packet, at the packet boundaries and
        one row off them, give 64 random valid rows the bits that one call of 512 gives them.
        """
        rng, lidar = np.random.default_rng(0), self.spec.lidar
        rows = tuple(
            values.astype(np.float32)
            for values in (
                rng.uniform(-1.0, 1.0, (512, 3)),
                rng.uniform(self._bound_lo, self._bound_hi, (512, 2)),
                rng.uniform(lidar.min_range, lidar.max_range, (512, lidar.num_rays)),
            )
        )
        reference = self._infer(rows)
        for packet in (1, 2, 4, 8, 16):
            calls = (slice(start, start + packet) for offset in (0, 1) for start in range(offset, 64, packet))
            if all(self._agrees(rows, reference, part) for part in calls):
                return packet
        return None

    def _agrees(self, rows: tuple[np.ndarray, ...], reference: list[np.ndarray], part: slice) -> bool:
        """Whether one unpadded call of ``rows[part]`` gives ``reference``'s outputs for them."""
        outputs = self._infer([a[part] for a in rows])
        return all(np.array_equal(out, ref[part]) for out, ref in zip(outputs, reference, strict=True))

    def _bound_single(self, state, disturbance_bound, lidar) -> bool:
        """Copies one query into the bound buffers and says whether it is valid.

        The general path's checks on the same float32 values, in fewer calls; False (also for
        inputs this path does not take: lists, integer arrays) sends the query down the general
        path, which raises the error that names the problem or evaluates it.
        """
        values = (state, disturbance_bound, lidar)
        for value, buffer in zip(values, self._inputs, strict=True):
            if not (
                isinstance(value, np.ndarray) and value.dtype.kind == "f" and value.shape == buffer.shape[1:]
            ):
                return False
        state_buffer, bound_buffer, lidar_buffer = self._inputs
        state_buffer[0] = state
        bound_buffer[0] = disturbance_bound
        lidar_buffer[0] = lidar
        # the float32 values as Python floats (exact), compared with float32 limits
        x, y, theta = state_buffer[0].tolist()
        bound = bound_buffer[0].tolist()
        lo, hi = self._bound_range
        # a NaN fails every comparison and an infinity every range, so these also check finiteness
        return bool(
            math.isfinite(x + y + theta)
            and lo[0] <= bound[0] <= hi[0]
            and lo[1] <= bound[1] <= hi[1]
            and lidar_buffer.min() >= self._lidar_range[0]
            and lidar_buffer.max() <= self._lidar_range[1]
        )


def _validated(name: str, value: np.ndarray, width: int) -> np.ndarray:
    """``value`` as a contiguous float32 (B, width) array, or a ValueError naming the problem."""
    array = np.asarray(value)
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise ValueError(f"{name} must be a real array, got dtype {array.dtype}")
    if array.ndim == 1:
        array = array[None]
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must have shape (B, {width}) or ({width},), got {np.shape(value)}")
    array = np.ascontiguousarray(array, dtype=np.float32)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds NaN or infinite values")
    return array
