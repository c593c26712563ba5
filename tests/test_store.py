"""The grid store's file format: round trip, determinism, corruption detection, no pickle."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from data.settings import GenerationSpec
from data.store import (
    CorruptFileError,
    EnvironmentGrid,
    GridStore,
    ManifestMismatchError,
    ensure_manifest,
    make_manifest,
    read_environment,
    write_environment,
)


def example_grid(index: int = 7) -> EnvironmentGrid:
    rng = np.random.default_rng(index)
    return EnvironmentGrid(
        index=index,
        obstacles=rng.uniform(size=(3, 3)),
        disturbance_bound=np.array([0.4, 1.3]),
        value=rng.normal(size=(5, 6, 4)).astype(np.float32),
        residual_max_abs_change=0.25,
        residual_sign_change_fraction=0.01,
    )


def test_round_trip_and_same_bytes(tmp_path: Path) -> None:
    grid = example_grid()
    first, second = tmp_path / "a" / "env_000007.npz", tmp_path / "b" / "env_000007.npz"
    first.parent.mkdir()
    second.parent.mkdir()
    write_environment(first, grid)
    write_environment(second, grid)
    assert first.read_bytes() == second.read_bytes()
    loaded = read_environment(first, shape=(5, 6, 4))
    assert loaded.index == 7
    np.testing.assert_array_equal(loaded.value, grid.value)
    np.testing.assert_array_equal(loaded.obstacles, grid.obstacles)
    assert loaded.residual_max_abs_change == 0.25
    assert list(tmp_path.glob("*/.*tmp")) == []


def test_truncated_file_is_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "env_000007.npz"
    write_environment(path, example_grid())
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(CorruptFileError, match="env_000007"):
        read_environment(path)


def test_changed_value_fails_its_checksum(tmp_path: Path) -> None:
    path = tmp_path / "env_000007.npz"
    grid = example_grid()
    write_environment(path, grid)
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["value"][0, 0, 0] += 1.0
    np.savez(path, **arrays)
    with pytest.raises(CorruptFileError, match="checksum"):
        read_environment(path)


def test_wrong_shape_and_pickled_members_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "env_000007.npz"
    write_environment(path, example_grid())
    with pytest.raises(CorruptFileError, match="expected float32"):
        read_environment(path, shape=(5, 6, 5))
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        member = io.BytesIO()
        np.lib.format.write_array(member, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        archive.writestr("value.npy", member.getvalue())
    path.write_bytes(buffer.getvalue())
    with pytest.raises(CorruptFileError):
        read_environment(path)


def test_manifest_mismatch_names_the_keys(tmp_path: Path, compose_config) -> None:
    spec = GenerationSpec.from_config(compose_config("generate", ["experiment=smoke"]))
    other = GenerationSpec.from_config(
        compose_config("generate", ["experiment=smoke", "grid.shape=[21,21,10]", "seed=3"])
    )
    ensure_manifest(tmp_path, make_manifest(spec, "train", 4, {"jax": "1"}))
    # the writer's package versions do not make a store different
    ensure_manifest(tmp_path, make_manifest(spec, "train", 4, {"jax": "2"}))
    with pytest.raises(ManifestMismatchError) as info:
        ensure_manifest(tmp_path, make_manifest(other, "train", 4, {"jax": "1"}))
    assert "grid.shape" in str(info.value) and "seed" in str(info.value)
    assert "num_environments" not in str(info.value)
    assert GridStore(tmp_path).spec == spec


def test_missing_store_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="make data"):
        GridStore.open(tmp_path, "train")
