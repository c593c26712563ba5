"""The grid store (docs/concepts.md): one folder per split with a manifest and one file per environment.

Layout of ``<artifacts>/grids/<split>/``:

- ``manifest.json``: the resolved generation spec, the split, the environment count and the
  package versions that wrote it.
- ``env_NNNNNN.npz``: ``obstacles`` (n, 3) float64 (cx, cy, r) m; ``disturbance_bound`` (2,)
  float64 (m/s, rad/s); ``value`` (Nx, Ny, Ntheta) float32 m; ``value_sha256``; and the residual
  change of V over the solver's convergence window.

Writes go to a temporary name and are renamed into place, so a crash never leaves a file that
looks whole; files are written byte-for-byte deterministically (fixed zip timestamps). Reads
never unpickle and verify the value checksum.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from data.settings import GenerationSpec
from ocr_vn.utils import atomic_write_bytes, flatten

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
_ENV_FILE = re.compile(r"^env_(\d{6})\.npz$")
_KEYS = (
    "obstacles",
    "disturbance_bound",
    "value",
    "value_sha256",
    "residual_max_abs_change",
    "residual_sign_change_fraction",
)
# keys of the manifest that describe the writer rather than the data
_INFORMATIONAL = ("versions",)
# environments are pure functions of (seed, split, index), so a store may grow or shrink safely
_RESIZABLE = ("num_environments",)


class CorruptFileError(ValueError):
    """An environment file that is partial, malformed or fails its checksum."""


class ManifestMismatchError(ValueError):
    """A store whose manifest disagrees with the configuration asked for."""


@dataclass(frozen=True)
class EnvironmentGrid:
    """One stored environment with its solved value grid (shapes as in the module docstring)."""

    index: int
    obstacles: np.ndarray
    disturbance_bound: np.ndarray
    value: np.ndarray
    residual_max_abs_change: float
    residual_sign_change_fraction: float


def environment_filename(index: int) -> str:
    return f"env_{index:06d}.npz"


def value_checksum(value: np.ndarray) -> str:
    """SHA-256 of the float32 value grid's C-order bytes."""
    return hashlib.sha256(np.ascontiguousarray(value, dtype=np.float32).tobytes()).hexdigest()


def write_environment(path: Path, grid: EnvironmentGrid) -> None:
    """Writes ``grid`` to ``path`` atomically and deterministically."""
    arrays = {
        "obstacles": np.asarray(grid.obstacles, dtype=np.float64),
        "disturbance_bound": np.asarray(grid.disturbance_bound, dtype=np.float64),
        "value": np.ascontiguousarray(grid.value, dtype=np.float32),
        "value_sha256": np.array(value_checksum(grid.value)),
        "residual_max_abs_change": np.array(grid.residual_max_abs_change, dtype=np.float64),
        "residual_sign_change_fraction": np.array(grid.residual_sign_change_fraction, dtype=np.float64),
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, array in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, array, allow_pickle=False)
            # a fixed timestamp makes the bytes a pure function of the data
            archive.writestr(
                zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)), member.getvalue()
            )
    atomic_write_bytes(Path(path), buffer.getvalue())


def read_arrays(path: Path, keys: tuple[str, ...], remedy: str = "") -> dict[str, np.ndarray]:
    """The arrays ``keys`` of an npz file, never unpickling.

    Raises:
        CorruptFileError: the file is unreadable or truncated, or lacks a key; the message names
            the file and ends with ``remedy`` (say, "; delete it to re-solve").
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise CorruptFileError(f"{path} lacks {missing}{remedy}")
            return {k: data[k] for k in keys}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        if isinstance(err, CorruptFileError):
            raise
        raise CorruptFileError(f"{path} cannot be read: {err}{remedy}") from err


def read_environment(path: Path, shape: tuple[int, int, int] | None = None) -> EnvironmentGrid:
    """Reads and verifies one environment file.

    Raises:
        CorruptFileError: the file is truncated, lacks a key, has a wrong shape (when ``shape``
            is given) or fails its checksum.
    """
    path = Path(path)
    match = _ENV_FILE.match(path.name)
    if match is None:
        raise ValueError(f"{path} is not an environment file (expected env_NNNNNN.npz)")
    arrays = read_arrays(path, _KEYS)
    value = arrays["value"]
    if value.dtype != np.float32 or value.ndim != 3 or (shape is not None and value.shape != tuple(shape)):
        raise CorruptFileError(f"{path}: value is {value.dtype}{value.shape}, expected float32{shape}")
    if arrays["obstacles"].ndim != 2 or arrays["obstacles"].shape[1] != 3:
        raise CorruptFileError(f"{path}: obstacles have shape {arrays['obstacles'].shape}, expected (n, 3)")
    if arrays["disturbance_bound"].shape != (2,):
        raise CorruptFileError(f"{path}: disturbance_bound has shape {arrays['disturbance_bound'].shape}")
    if value_checksum(value) != str(arrays["value_sha256"]):
        raise CorruptFileError(f"{path}: value checksum mismatch")
    return EnvironmentGrid(
        index=int(match.group(1)),
        obstacles=arrays["obstacles"],
        disturbance_bound=arrays["disturbance_bound"],
        value=value,
        residual_max_abs_change=float(arrays["residual_max_abs_change"]),
        residual_sign_change_fraction=float(arrays["residual_sign_change_fraction"]),
    )


def make_manifest(
    spec: GenerationSpec, split: str, num_environments: int, versions: Mapping[str, str]
) -> dict:
    """The manifest of one split."""
    return {
        "format": FORMAT_VERSION,
        "split": split,
        "num_environments": int(num_environments),
        **spec.to_dict(),
        "versions": dict(versions),
    }


def manifest_differences(stored: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    """Human-readable differences between two manifests, ignoring informational keys."""
    ignored = _INFORMATIONAL + _RESIZABLE
    a = {k: v for k, v in flatten(stored).items() if k.split(".")[0] not in ignored}
    b = {k: v for k, v in flatten(wanted).items() if k.split(".")[0] not in ignored}
    # JSON turns tuples into lists; compare through the same round trip
    a, b = json.loads(json.dumps(a)), json.loads(json.dumps(b))
    return [
        f"{k}: store has {a.get(k)!r}, config asks {b.get(k)!r}"
        for k in sorted(a.keys() | b.keys())
        if a.get(k) != b.get(k)
    ]


def ensure_manifest(split_dir: Path, manifest: Mapping[str, Any]) -> None:
    """Creates ``split_dir`` with ``manifest``, or checks that the existing one agrees.

    A store that differs only in its environment count is resized: the manifest takes the new
    count, and files beyond it are no longer listed by ``GridStore``.

    Raises:
        ManifestMismatchError: naming every differing key; the store is never mixed.
    """
    split_dir = Path(split_dir)
    split_dir.mkdir(parents=True, exist_ok=True)
    path = split_dir / MANIFEST
    if path.exists():
        stored = json.loads(path.read_text())
        differences = manifest_differences(stored, manifest)
        if differences:
            raise ManifestMismatchError(
                f"{path} was written by a different configuration; use another paths.artifacts or delete "
                f"the store. Differences:\n  " + "\n  ".join(differences)
            )
        if stored.get("num_environments") == manifest["num_environments"]:
            return
    atomic_write_bytes(path, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())


class GridStore:
    """Reader of one split of the grid store.

    Args:
        split_dir: ``<artifacts>/grids/<split>``, holding ``manifest.json``.
    """

    def __init__(self, split_dir: Path | str):
        self.root = Path(split_dir)
        path = self.root / MANIFEST
        if not path.is_file():
            raise FileNotFoundError(f"no grid store at {self.root}: {MANIFEST} is missing (run `make data`)")
        self.manifest: dict[str, Any] = json.loads(path.read_text())
        self.spec = GenerationSpec.from_manifest(self.manifest)
        count = self.manifest["num_environments"]
        self.indices: list[int] = sorted(
            index
            for p in self.root.iterdir()
            if (m := _ENV_FILE.match(p.name)) and (index := int(m.group(1))) < count
        )

    @classmethod
    def open(cls, artifacts: Path | str, split: str) -> GridStore:
        return cls(Path(artifacts) / "grids" / split)

    def __len__(self) -> int:
        return len(self.indices)

    def path(self, index: int) -> Path:
        return self.root / environment_filename(index)

    def load(self, index: int) -> EnvironmentGrid:
        """Environment ``index``, verified against its checksum and the manifest's grid shape."""
        return read_environment(self.path(index), shape=self.spec.grid.shape)

    @property
    def complete(self) -> bool:
        """Whether every environment that the manifest announces is present."""
        return self.indices == list(range(self.manifest["num_environments"]))
