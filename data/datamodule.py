"""Streaming training pairs from the grid store (docs/data.md).

``PairStream`` is an IterableDataset that yields whole batches of E environments x O origins x
S states. Each DataLoader worker (and each DDP rank) takes a disjoint share of the environment
files and holds only a bounded LRU of recently used grids. A training stream is a pure function
of (seed, epoch, worker); a validation stream draws each environment's pairs from a generator
seeded by (seed, environment index), so the same pairs are scored every epoch, whatever the
worker count.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from data.pairs import GridCache, Pairs, PairSampler, SamplingSpec
from data.store import MANIFEST, GridStore
from ocr_vn.spec import DeploymentSpec, LidarSpec
from ocr_vn.utils import check_integer

Batch = dict[str, torch.Tensor]
BATCH_KEYS = ("state", "disturbance_bound", "lidar", "value", "grad")


def collate(pairs: list[Pairs]) -> Batch:
    """One batch of float32 tensors from the pairs of several environments."""
    return {key: torch.from_numpy(np.concatenate([getattr(p, key) for p in pairs])) for key in BATCH_KEYS}


def _rank() -> tuple[int, int]:
    """(rank, world size) of this DDP process; (0, 1) without DDP."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def _shard() -> tuple[int, int]:
    """(index, count) of this process's share: DDP rank and DataLoader worker together."""
    rank, world = _rank()
    info = get_worker_info()
    worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
    return rank * workers + worker, world * workers


class PairStream(IterableDataset):
    """Batches of pairs from one split of the grid store.

    Args:
        store_dir: ``<artifacts>/grids/<split>``.
        sampling: origins, states and sensor.
        environments_per_batch: E.
        batches: batches per pass over all shards (training); ignored for validation, which
            makes one pass over its environments, E at a time.
        seed: the stream's seed.
        epoch: training epoch, part of the training stream's seed.
        train: training stream (random environments) or validation stream (fixed pairs).
        cache_size: prepared environments kept per worker.
        limit: use only the first ``limit`` environments of the split (None: all).
        workers: the DataLoader's worker count (for ``len``; 0 counts as 1).
    """

    def __init__(
        self,
        store_dir: Path | str,
        sampling: SamplingSpec,
        environments_per_batch: int,
        batches: int,
        seed: int,
        epoch: int = 0,
        train: bool = True,
        cache_size: int = 32,
        limit: int | None = None,
        workers: int = 0,
    ):
        super().__init__()
        self.limit = limit
        self.workers = max(workers, 1)
        self.store_dir = Path(store_dir)
        self.sampling = sampling
        self.environments_per_batch = environments_per_batch
        self.batches = batches
        self.seed = seed
        self.epoch = epoch
        self.train = train
        self.cache_size = cache_size

    def shard_environments(self, store: GridStore, shard: int, shards: int) -> list[int]:
        """The environment indices of one shard (disjoint between shards)."""
        return store.indices[: self.limit][shard::shards]

    def __len__(self) -> int:
        """Batches this process's DataLoader yields (all its workers together)."""
        rank, world = _rank()
        shards = world * self.workers
        if self.train:
            return self.batches // shards * self.workers
        indices = GridStore(self.store_dir).indices[: self.limit]
        shares = (len(indices[rank * self.workers + w :: shards]) for w in range(self.workers))
        return sum(-(-n // self.environments_per_batch) for n in shares)

    def __iter__(self) -> Iterator[Batch]:
        store = GridStore(self.store_dir)
        shard, shards = _shard()
        environments = self.shard_environments(store, shard, shards)
        cache = GridCache(store, self.cache_size)
        sampler = PairSampler(store.spec.grid, store.spec.environments.robot_radius, self.sampling)
        per_batch = self.environments_per_batch
        if self.train:
            if len(environments) < per_batch:
                raise ValueError(
                    f"{self.store_dir}: shard {shard} of {shards} holds {len(environments)} environments, "
                    f"fewer than data.environments_per_batch={per_batch}; lower it or the worker count"
                )
            rng = np.random.default_rng([self.seed, self.epoch, shard])
            for _ in range(self.batches // shards):
                chosen = rng.choice(environments, size=per_batch, replace=False)
                yield collate([sampler.sample(cache[int(i)], rng) for i in chosen])
        else:
            for start in range(0, len(environments), per_batch):
                chunk = environments[start : start + per_batch]
                pairs = [sampler.sample(cache[i], np.random.default_rng([self.seed, i])) for i in chunk]
                yield collate(pairs)


class GridPairDataModule(L.LightningDataModule):
    """Training and validation pairs streamed from ``<artifacts>/grids``.

    The training stream reseeds every epoch from ``trainer.current_epoch``; run the trainer with
    ``reload_dataloaders_every_n_epochs=1`` so that each epoch gets fresh pairs.

    Args:
        grids: the store's root, ``<artifacts>/grids``.
        environments_per_batch: E (paper 10).
        origins_per_environment: O (paper 10).
        states_per_origin: S (paper 500).
        ego_radius, rel_radius: m (paper 4 and 1).
        lidar: keyword arguments of ``LidarSpec``.
        train_batches_per_epoch: batches per training epoch, a multiple of the shard count.
        val_environments: how many validation environments are scored (None: all).
        num_workers: DataLoader workers; each takes a disjoint share of environments.
        cache_size: prepared environments kept per worker.
        seed, val_seed: seeds of the training and validation streams.
        max_tries: rejection rounds of the origin and state samplers.
        multiprocessing_context: how workers start ("fork", "spawn"; None: the platform's default).
        near_fraction, near_distance: the share of origins drawn with clearance below
            near_distance (m), where V changes sign (``data.pairs.SamplingSpec``; paper 0).
    """

    def __init__(
        self,
        grids: str | Path,
        environments_per_batch: int = 10,
        origins_per_environment: int = 10,
        states_per_origin: int = 500,
        ego_radius: float = 4.0,
        rel_radius: float = 1.0,
        lidar: dict | None = None,
        train_batches_per_epoch: int = 100,
        val_environments: int | None = None,
        num_workers: int = 0,
        cache_size: int = 32,
        seed: int = 0,
        val_seed: int = 1234,
        max_tries: int = 50,
        multiprocessing_context: str | None = None,
        near_fraction: float = 0.0,
        near_distance: float = 1.0,
    ):
        super().__init__()
        self.grids = Path(grids)
        self.sampling = SamplingSpec(
            origins_per_environment=origins_per_environment,
            states_per_origin=states_per_origin,
            ego_radius=ego_radius,
            rel_radius=rel_radius,
            lidar=LidarSpec(**dict(lidar or {})),
            max_tries=max_tries,
            near_fraction=near_fraction,
            near_distance=near_distance,
        )
        for name, value, least in (
            ("environments_per_batch", environments_per_batch, 1),
            ("train_batches_per_epoch", train_batches_per_epoch, 1),
            ("num_workers", num_workers, 0),
            ("cache_size", cache_size, 1),
        ):
            check_integer(f"data.{name}", value, least)
        if val_environments is not None and val_environments < 1:
            raise ValueError(f"data.val_environments must be positive or null, got {val_environments}")
        self.environments_per_batch = int(environments_per_batch)
        self.train_batches_per_epoch = int(train_batches_per_epoch)
        self.val_environments = val_environments
        self.num_workers = int(num_workers)
        self.cache_size = int(cache_size)
        self.seed, self.val_seed = int(seed), int(val_seed)
        self.multiprocessing_context = multiprocessing_context if self.num_workers else None
        self.train_store: GridStore | None = None
        self.val_store: GridStore | None = None

    @property
    def batch_size(self) -> int:
        """Pairs per batch, E * O * S."""
        return self.environments_per_batch * self.sampling.pairs_per_environment

    def _shards(self) -> int:
        world = self.trainer.world_size if self.trainer is not None else 1
        return world * max(self.num_workers, 1)

    def setup(self, stage: str | None = None) -> None:
        """Opens both splits and checks that they and the batch settings fit together."""
        self.train_store = self._open("train")
        self.val_store = self._open("val")
        train_grid, val_grid = self.train_store.manifest["grid"], self.val_store.manifest["grid"]
        if train_grid != val_grid:
            raise ValueError(f"{self.grids}: train grid {train_grid} differs from val grid {val_grid}")
        shards = self._shards()
        if self.train_batches_per_epoch % shards:
            raise ValueError(
                f"data.train_batches_per_epoch={self.train_batches_per_epoch} must be a multiple of the "
                f"{shards} shards (DDP ranks x data.num_workers)"
            )
        if len(self.train_store) // shards < self.environments_per_batch:
            raise ValueError(
                f"{self.train_store.root} holds {len(self.train_store)} environments: with {shards} shards, "
                f"each has fewer than data.environments_per_batch={self.environments_per_batch}"
            )

    def _open(self, split: str) -> GridStore:
        if not (self.grids / split / MANIFEST).is_file():
            raise FileNotFoundError(
                f"the grid store {self.grids} has no {split} split ({self.grids / split / MANIFEST} is "
                f"missing); run `make data`"
            )
        store = GridStore(self.grids / split)
        if len(store) == 0:
            raise ValueError(f"the {split} split at {store.root} holds no environments; run `make data`")
        return store

    @property
    def deployment_spec(self) -> DeploymentSpec:
        """The contract of a network trained on these pairs (uncalibrated); available after ``setup``."""
        if self.train_store is None:
            raise RuntimeError("call setup() before reading deployment_spec")
        return self.train_store.spec.deployment_spec(self.sampling.lidar, self.sampling.rel_radius)

    def _loader(self, stream: PairStream) -> DataLoader:
        return DataLoader(
            stream,
            batch_size=None,
            num_workers=self.num_workers,
            multiprocessing_context=self.multiprocessing_context,
        )

    def train_dataloader(self) -> DataLoader:
        epoch = self.trainer.current_epoch if self.trainer is not None else 0
        stream = PairStream(
            self.train_store.root,
            self.sampling,
            self.environments_per_batch,
            self.train_batches_per_epoch,
            seed=self.seed,
            epoch=epoch,
            cache_size=self.cache_size,
            workers=self.num_workers,
        )
        return self._loader(stream)

    def val_dataloader(self) -> DataLoader:
        stream = PairStream(
            self.val_store.root,
            self.sampling,
            self.environments_per_batch,
            batches=0,
            seed=self.val_seed,
            train=False,
            cache_size=self.cache_size,
            limit=self.val_environments,
            workers=self.num_workers,
        )
        return self._loader(stream)
