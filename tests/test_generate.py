"""``python -m data.generate`` end to end on experiment=smoke: determinism, resume, refusal."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from data.environments import SPLITS, sample_environment
from data.generate import generate, shard_indices
from data.settings import EnvironmentRanges
from data.store import GridStore, ManifestMismatchError

REPO = Path(__file__).resolve().parents[1]


def smoke(compose_config, artifacts: Path, *overrides: str):
    return compose_config("generate", ["experiment=smoke", f"paths.artifacts={artifacts}", *overrides])


def store_bytes(artifacts: Path) -> dict[str, bytes]:
    return {str(p.relative_to(artifacts)): p.read_bytes() for p in sorted(artifacts.rglob("env_*.npz"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, compose_config) -> tuple[Path, dict[str, bytes]]:
    """A complete smoke store, generated once for the module."""
    artifacts = tmp_path_factory.mktemp("reference")
    summary = generate(smoke(compose_config, artifacts))
    assert (summary.written, summary.skipped, summary.regenerated) == (11, 0, 0)
    return artifacts, store_bytes(artifacts)


def test_store_layout_and_contents(reference) -> None:
    artifacts, files = reference
    counts = {"calib": 3, "test": 2, "train": 4, "val": 2}
    assert sorted(files) == [f"grids/{s}/env_{i:06d}.npz" for s, n in counts.items() for i in range(n)]
    for split, count in counts.items():
        manifest = GridStore.open(artifacts, split).manifest
        assert (manifest["split"], manifest["num_environments"]) == (split, count)
    store = GridStore.open(artifacts, "train")
    assert store.complete and len(store) == 4
    assert store.manifest["grid"]["shape"] == [21, 21, 12]
    assert store.manifest["grid"]["periodic_dims"] == [2]
    assert store.manifest["environments"]["robot_radius"] == 0.3
    assert "hj-reachability" in store.manifest["versions"]
    grid = store.load(2)
    expected = sample_environment(store.spec.environments, store.spec.seed, "train", 2)
    np.testing.assert_array_equal(grid.obstacles, expected.obstacles)
    np.testing.assert_array_equal(grid.disturbance_bound, expected.disturbance_bound)
    assert grid.value.shape == (21, 21, 12) and np.isfinite(grid.value).all()


def test_same_seed_same_bytes(reference, compose_config, tmp_path: Path) -> None:
    _, files = reference
    generate(smoke(compose_config, tmp_path))
    assert store_bytes(tmp_path) == files


def test_resume_replaces_missing_and_truncated_files(reference, compose_config, tmp_path: Path) -> None:
    _, files = reference
    generate(smoke(compose_config, tmp_path))
    (tmp_path / "grids/train/env_000001.npz").unlink()
    truncated = tmp_path / "grids/val/env_000000.npz"
    truncated.write_bytes(truncated.read_bytes()[:1000])
    summary = generate(smoke(compose_config, tmp_path))
    assert (summary.written, summary.regenerated, summary.skipped) == (2, 1, 9)
    assert store_bytes(tmp_path) == files
    again = generate(smoke(compose_config, tmp_path))
    assert (again.written, again.skipped) == (0, 11)


def test_store_grows_and_shrinks_with_the_counts(reference, compose_config, tmp_path: Path) -> None:
    _, files = reference
    generate(smoke(compose_config, tmp_path))
    grown = generate(smoke(compose_config, tmp_path, "num_train=6"))
    assert (grown.written, grown.skipped) == (2, 11)
    assert len(GridStore.open(tmp_path, "train")) == 6
    generate(smoke(compose_config, tmp_path, "num_train=3"))
    shrunk = GridStore.open(tmp_path, "train")
    assert shrunk.indices == [0, 1, 2] and shrunk.complete
    assert {k: v for k, v in store_bytes(tmp_path).items() if k in files} == files


def test_a_store_of_train_and_val_alone_gains_the_new_splits_and_keeps_its_files(
    reference, compose_config, tmp_path: Path
) -> None:
    _, files = reference
    generate(smoke(compose_config, tmp_path))
    for split in ("calib", "test"):  # a store written before these splits existed
        shutil.rmtree(tmp_path / "grids" / split)
    summary = generate(smoke(compose_config, tmp_path))
    assert (summary.written, summary.skipped) == (5, 6)
    assert store_bytes(tmp_path) == files


def test_shards_fill_one_store_without_overlap(reference, compose_config, tmp_path: Path) -> None:
    _, files = reference
    assert sorted([*shard_indices(7, 0, 3), *shard_indices(7, 1, 3), *shard_indices(7, 2, 3)]) == list(
        range(7)
    )
    first = generate(smoke(compose_config, tmp_path, "shard=0", "num_shards=2"))
    second = generate(smoke(compose_config, tmp_path, "shard=1", "num_shards=2"))
    assert first.written + second.written == 11 and second.skipped == 0
    assert store_bytes(tmp_path) == files


def test_no_two_splits_share_an_environment() -> None:
    ranges = EnvironmentRanges()
    drawn = {
        split: {sample_environment(ranges, 0, split, i).obstacles.tobytes() for i in range(50)}
        for split in SPLITS
    }
    assert set(SPLITS) == {"train", "val", "calib", "test"}
    for a in SPLITS:
        assert len(drawn[a]) == 50
        for b in SPLITS:
            assert a == b or not drawn[a] & drawn[b]


def test_adding_splits_left_the_train_and_val_environments_as_they_were() -> None:
    # validation environment 20 of the default seed, one obstacle of radius 0.11 m
    # (docs/decisions/thin-obstacles.md), as every store written before the calib and test splits holds it
    env = sample_environment(EnvironmentRanges(), 0, "val", 20)
    np.testing.assert_allclose(env.obstacles, [[-0.996, 3.7916, 0.1126]], atol=1e-4)
    np.testing.assert_allclose(env.disturbance_bound, [0.4917, 1.3239], atol=1e-4)
    first = sample_environment(EnvironmentRanges(), 0, "train", 0)
    assert len(first.obstacles) == 9
    np.testing.assert_allclose(first.obstacles[0], [-2.3021, -4.5903, 0.4804], atol=1e-4)


def test_mismatched_store_is_refused_before_solving(reference, compose_config, tmp_path: Path) -> None:
    generate(smoke(compose_config, tmp_path))
    before = store_bytes(tmp_path)
    with pytest.raises(ManifestMismatchError, match=r"solver\.accuracy"):
        generate(smoke(compose_config, tmp_path, "solver.accuracy=medium"))
    assert store_bytes(tmp_path) == before


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("environments.obstacle_radius=[1.0,0.1]", "obstacle_radius is reversed"),
        ("environments.obstacle_radius=[0.0,1.0]", "obstacle_radius must be positive"),
        ("environments.num_obstacles=[0,3]", "num_obstacles"),
        ("environments.obstacle_center=[5.0,-5.0]", "obstacle_center is reversed"),
        ("environments.dbar_xy=[-0.5,1.0]", "dbar_xy"),
        ("environments.dbar_theta=[2.0,1.0]", "dbar_theta is reversed"),
        ("environments.robot_radius=0", "robot_radius"),
        ("grid.shape=[0,21,12]", r"grid.shape\[0\]"),
        ("grid.lo=[5.0,-5.0,-3.141592653589793]", "grid axis 0 is empty or reversed"),
        ("grid.hi=[5.0,5.0,3.0]", "must span 2 pi"),
        ("solver.horizon=-1.0", "solver.horizon"),
        ("solver.convergence_window=3.0", "convergence_window"),
        ("solver.accuracy=ultra", "solver.accuracy"),
        (
            "dynamics.v=[2.0,0.0]",
            r"control box v must be a finite \[low, high\] with low <= high, got \[2.0, 0.0\]",
        ),
        ("num_train=-1", "num_train"),
        ("num_shards=0", "num_shards"),
        ("shard=2", "shard must be an integer in"),
    ],
)
def test_bad_config_fails_before_any_work(
    compose_config, tmp_path: Path, override: str, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        generate(smoke(compose_config, tmp_path, override))
    assert not (tmp_path / "grids").exists()


def test_command_line_multirun_with_joblib(reference, tmp_path: Path) -> None:
    _, files = reference
    command = [
        sys.executable, "-m", "data.generate", "-m", "experiment=smoke", f"paths.artifacts={tmp_path}",
        "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "shard=0,1", "num_shards=2",
        f"hydra.sweep.dir={tmp_path / 'multirun'}",
    ]  # fmt: skip
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "s/env" in result.stdout + result.stderr
    assert store_bytes(tmp_path) == files
