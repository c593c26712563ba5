"""Training pairs and their streaming from the grid store (docs/data.md)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from data.datamodule import GridCache, GridPairDataModule, PairStream
from data.failure import signed_distance
from data.fields import interpolate
from data.geometry import LidarSpec, from_origin_frame, render_scan
from data.pairs import PairSampler, PreparedEnvironment, SamplingSpec
from data.settings import GridSpec
from data.store import GridStore

SMALL = dict(
    environments_per_batch=2, origins_per_environment=3, states_per_origin=40, train_batches_per_epoch=4
)
GRID = GridSpec(lo=(-5.0, -5.0, -np.pi), hi=(5.0, 5.0, np.pi), shape=(21, 21, 12))


def batches(loader) -> list[dict[str, torch.Tensor]]:
    return [dict(b) for b in loader]


def datamodule(grids: Path, **overrides) -> GridPairDataModule:
    # workers are spawned: this test process has imported JAX, whose threads make fork unsafe
    dm = GridPairDataModule(grids, **{**SMALL, **overrides})
    dm.setup("fit")
    return dm


def synthetic(obstacles: np.ndarray, index: int = 0) -> PreparedEnvironment:
    field = np.zeros(GRID.shape + (4,), dtype=np.float32)
    return PreparedEnvironment(index, obstacles, np.array([0.5, 1.0]), field)


def test_batch_shapes_units_and_labels(pair_grids: Path) -> None:
    dm = datamodule(pair_grids)
    batch = next(iter(dm.train_dataloader()))
    n = dm.batch_size
    assert n == 2 * 3 * 40
    shapes = {k: tuple(v.shape) for k, v in batch.items()}
    assert shapes == {
        "state": (n, 3),
        "disturbance_bound": (n, 2),
        "lidar": (n, 100),
        "value": (n,),
        "grad": (n, 3),
    }
    assert all(v.dtype == torch.float32 for v in batch.values())
    assert torch.all(torch.linalg.norm(batch["state"][:, :2], dim=1) <= 1.0 + 1e-6)
    assert torch.all((batch["state"][:, 2] >= -np.pi) & (batch["state"][:, 2] < np.pi))
    assert torch.all((batch["lidar"] >= 0.2) & (batch["lidar"] <= 10.0))
    assert torch.isfinite(batch["value"]).all() and torch.isfinite(batch["grad"]).all()
    assert dm.deployment_spec.disturbance_hi == (1.0, 2.0)


def test_pairs_agree_with_the_grid_in_the_origin_frame(pair_grids: Path) -> None:
    store = GridStore(pair_grids / "train")
    environment = PreparedEnvironment.from_grid(store.load(3), store.spec.grid)
    sampler = PairSampler(
        store.spec.grid, 0.3, SamplingSpec(origins_per_environment=4, states_per_origin=100)
    )
    pairs = sampler.sample(environment, np.random.default_rng(0))
    origin_of_pair = np.repeat(pairs.origin, 100, axis=0)
    world = from_origin_frame(pairs.state.astype(np.float64), origin_of_pair)
    labels = interpolate(environment.field, store.spec.grid, world)
    np.testing.assert_allclose(pairs.value, labels[:, 0], atol=1e-4)
    # the gradient rotates with the origin: |grad_xy| is frame-independent, the components are not
    np.testing.assert_allclose(
        np.linalg.norm(pairs.grad[:, :2], axis=1), np.linalg.norm(labels[:, 1:3], axis=1), atol=1e-4
    )
    np.testing.assert_allclose(pairs.grad[:, 2], labels[:, 3], atol=1e-5)
    np.testing.assert_allclose(
        pairs.lidar[::100], render_scan(pairs.origin, environment.obstacles, LidarSpec()), atol=1e-5
    )
    np.testing.assert_allclose(
        pairs.disturbance_bound, np.broadcast_to(environment.disturbance_bound, (400, 2)), rtol=1e-7
    )


def test_states_behind_obstacles_are_never_sampled_and_open_ones_are() -> None:
    obstacles = np.array([[0.6, 0.0, 0.2]])
    environment = synthetic(obstacles)
    sampler = PairSampler(GRID, 0.1, SamplingSpec(origins_per_environment=1, states_per_origin=4000))
    origin = np.array([[0.0, 0.0, 0.7]])
    scan = render_scan(origin, obstacles, sampler.spec.lidar)
    states = sampler.sample_states(environment, origin, scan, np.random.default_rng(0))[0]
    # an independent check: march each sight line and look for points inside the obstacle
    t = np.linspace(0, 1, 400)[:, None, None]
    along = t * states[None, :, :2]
    inside = np.hypot(along[..., 0] - 0.6, along[..., 1]) < 0.2
    assert not inside.any()
    # the shadow (bearing within asin(0.2 / 0.6) of +x, beyond the obstacle) is empty; the open disc is not
    bearing = np.arctan2(states[:, 1], states[:, 0])
    distance = np.hypot(states[:, 0], states[:, 1])
    assert not np.any((np.abs(bearing) < np.arcsin(0.2 / 0.6) - 0.01) & (distance > 0.8))
    sector = ((bearing + np.pi) // (np.pi / 4)).astype(int)
    open_sectors = np.bincount(sector[distance > 0.5], minlength=8)
    assert np.all(open_sectors[[0, 1, 2, 5, 6, 7]] > 100)


def test_training_stream_is_reproducible_and_changes_with_the_epoch(pair_grids: Path) -> None:
    loader = datamodule(pair_grids).train_dataloader()
    first = batches(loader)
    second = batches(datamodule(pair_grids).train_dataloader())
    assert len(first) == len(loader) == 4
    for a, b in zip(first, second, strict=True):
        assert all(torch.equal(a[k], b[k]) for k in a)
    other_epoch = PairStream(pair_grids / "train", datamodule(pair_grids).sampling, 2, 4, seed=0, epoch=1)
    assert not torch.equal(next(iter(other_epoch))["state"], first[0]["state"])


def test_workers_take_disjoint_environments_reproducibly(pair_grids: Path) -> None:
    loader = datamodule(pair_grids, num_workers=2, multiprocessing_context="spawn").train_dataloader()
    run = batches(loader)
    assert len(loader) == len(run)
    again = batches(datamodule(pair_grids, num_workers=2, multiprocessing_context="spawn").train_dataloader())
    assert len(run) == 4
    for a, b in zip(run, again, strict=True):
        assert all(torch.equal(a[k], b[k]) for k in a)
    # the loader alternates workers; each environment has its own disturbance bound
    seen = [{tuple(row) for row in b["disturbance_bound"].numpy().tolist()} for b in run]
    worker0, worker1 = seen[0] | seen[2], seen[1] | seen[3]
    assert worker0 and worker1 and not worker0 & worker1


def test_validation_pairs_are_fixed_and_independent_of_workers(pair_grids: Path) -> None:
    def all_pairs(dm: GridPairDataModule) -> np.ndarray:
        rows = [
            torch.cat([b["state"], b["disturbance_bound"], b["value"][:, None]], 1)
            for b in dm.val_dataloader()
        ]
        table = torch.cat(rows).numpy()
        return table[np.lexsort(table.T)]

    single = all_pairs(datamodule(pair_grids))
    assert len(single) == 3 * 3 * 40
    np.testing.assert_array_equal(single, all_pairs(datamodule(pair_grids)))
    np.testing.assert_array_equal(
        single, all_pairs(datamodule(pair_grids, num_workers=2, multiprocessing_context="spawn"))
    )
    for workers in (0, 2):
        loader = datamodule(pair_grids, num_workers=workers, multiprocessing_context="spawn").val_dataloader()
        assert len(loader) == len(batches(loader))
    limited = datamodule(pair_grids, val_environments=1)
    assert sum(len(b["value"]) for b in limited.val_dataloader()) == 3 * 40


def test_cache_is_bounded(pair_grids: Path) -> None:
    cache = GridCache(GridStore(pair_grids / "train"), capacity=2)
    for index in range(5):
        assert cache[index].field.shape == (21, 21, 12, 4)
    assert len(cache) == 2


def test_missing_or_empty_splits_are_clear_errors(pair_grids: Path, tmp_path: Path) -> None:
    shutil.copytree(pair_grids / "train", tmp_path / "grids" / "train")
    with pytest.raises(FileNotFoundError, match="no val split"):
        datamodule(tmp_path / "grids")
    (tmp_path / "grids" / "val").mkdir()
    shutil.copy(pair_grids / "val" / "manifest.json", tmp_path / "grids" / "val")
    with pytest.raises(ValueError, match="holds no environments"):
        datamodule(tmp_path / "grids")


def test_batch_settings_that_do_not_fit_are_refused(pair_grids: Path) -> None:
    with pytest.raises(ValueError, match="environments_per_batch=9"):
        datamodule(pair_grids, environments_per_batch=9)
    with pytest.raises(ValueError, match="environments_per_batch=5"):
        datamodule(pair_grids, environments_per_batch=5, num_workers=2, multiprocessing_context="spawn")
    with pytest.raises(ValueError, match="train_batches_per_epoch=3"):
        datamodule(pair_grids, train_batches_per_epoch=3, num_workers=2, multiprocessing_context="spawn")
    with pytest.raises(ValueError, match="rel_radius"):
        datamodule(pair_grids, rel_radius=0.0)
    with pytest.raises(ValueError, match="num_rays"):
        datamodule(pair_grids, lidar={"num_rays": 1})


def test_origin_sampler_gives_up_with_the_environment_named() -> None:
    environment = synthetic(np.array([[0.0, 0.0, 7.0]]), index=42)
    sampler = PairSampler(GRID, 0.3, SamplingSpec(max_tries=5))
    with pytest.raises(ValueError, match="environment 42: found only 0 of 10 free origins"):
        sampler.sample_origins(environment, np.random.default_rng(0))


def test_manifests_of_the_splits_must_agree(pair_grids: Path, tmp_path: Path) -> None:
    shutil.copytree(pair_grids, tmp_path / "grids")
    manifest_path = tmp_path / "grids" / "val" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["grid"]["shape"] = [21, 21, 10]
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="differs from val grid"):
        datamodule(tmp_path / "grids")


def test_near_origins_lie_in_the_clearance_band_and_the_rest_anywhere_free() -> None:
    obstacles = np.array([[1.0, 1.0, 0.5], [-2.0, 0.5, 0.8]])
    spec = SamplingSpec(origins_per_environment=200, near_fraction=0.25, near_distance=0.6)
    origins = PairSampler(GRID, 0.3, spec).sample_origins(synthetic(obstacles), np.random.default_rng(0))
    clearance = signed_distance(origins[:, :2], obstacles, 0.3)
    assert origins.shape == (200, 3) and np.all(clearance > 0)
    assert np.all(clearance[150:] < 0.6)  # the near share, drawn last
    assert np.mean(clearance[:150] >= 0.6) > 0.5  # uniform free origins are mostly farther
    # an obstacle whose band lies outside the ego square: the near share falls back to free origins
    outside = np.array([[4.9, 4.9, 0.1]])
    fallback = PairSampler(GRID, 0.3, spec).sample_origins(synthetic(outside), np.random.default_rng(1))
    assert len(fallback) == 200 and np.all(signed_distance(fallback[:, :2], outside, 0.3) > 0)
    with pytest.raises(ValueError, match="near_fraction must lie in"):
        SamplingSpec(near_fraction=1.5)
