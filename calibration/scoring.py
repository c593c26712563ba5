"""V_psi and V on independent points drawn as the filter queries the network (docs/calibration.md).

Each point is its own draw of (environment, origin, scan, state): an environment of the split,
an origin in its free space, the scan rendered at that origin, and one state within
``calib_radius`` of it, through the datamodule's own sampler (``data.pairs``) with one state per
origin. No two points share a scan, so given the split's environments the points are i.i.d.,
which Theorem 1 needs. Environments stay shared between points: the split is a finite sample of
the environment distribution, and what that costs is measured by resampling whole environments
(``calibration.statistics.bootstrap_levels``) and by the test split.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace

import numpy as np
import torch
from tqdm import tqdm

from data.environments import SPLITS
from data.failure import signed_distance
from data.geometry import from_origin_frame
from data.pairs import GridCache, Pairs, PairSampler, SamplingSpec
from data.store import GridStore
from ocr_vn.siren import OCRValueNetwork


@dataclass(frozen=True)
class Scores:
    """The network's and the grid's value at N points, each with its own scan.

    Attributes:
        predicted, true: (N,) float32 V_psi and V in m.
        environment: (N,) int64 the store index of each point's environment.
        origin: (N, 3) float64 the world pose (m, m, rad) at which each point's scan was taken.
        state: (N, 3) float32 each point's x_r in its origin's frame (m, m, rad).
        disturbance_bound: (N, 2) float32 its environment's (dbar_xy m/s, dbar_theta rad/s).
        clearance: (N,) float64 l at the point's state: the robot disc's distance to the nearest
            obstacle (m), which bounds V from above; clearance - V is what the disturbance costs.
    """

    predicted: np.ndarray
    true: np.ndarray
    environment: np.ndarray
    origin: np.ndarray
    state: np.ndarray
    disturbance_bound: np.ndarray
    clearance: np.ndarray

    @property
    def scores(self) -> np.ndarray:
        """(N,) the paper's scores V_psi - V (m); positive means the network over-estimates safety."""
        return self.predicted - self.true

    def __len__(self) -> int:
        return len(self.true)


def independent_counts(store: GridStore, num_points: int, seed: int) -> dict[int, int]:
    """How many of ``num_points`` i.i.d. points fall in each environment: each point picks its
    environment uniformly from the split (a multinomial draw), independently of the others."""
    if len(store) == 0:
        raise ValueError(f"the split at {store.root} holds no environments; run `make data`")
    rng = np.random.default_rng([seed, 0])
    counts = rng.multinomial(num_points, np.full(len(store), 1 / len(store)))
    return {index: int(c) for index, c in zip(store.indices, counts, strict=True) if c}


def equal_counts(store: GridStore, per_environment: int) -> dict[int, int]:
    """``per_environment`` points in every environment of the split (the test split's check)."""
    if len(store) == 0:
        raise ValueError(f"the split at {store.root} holds no environments; run `make data`")
    return dict.fromkeys(store.indices, per_environment)


def predict(
    net: OCRValueNetwork, state: np.ndarray, disturbance_bound: np.ndarray, lidar: np.ndarray
) -> np.ndarray:
    """V_psi (P,) in m for float32 inputs (P, 3), (P, 2), (P, num_rays), forward only."""
    with torch.no_grad():
        return net(
            torch.from_numpy(state), torch.from_numpy(disturbance_bound), torch.from_numpy(lidar)
        ).numpy()


def _draws(
    store: GridStore, sampling: SamplingSpec, counts: Mapping[int, int], seed: int
) -> Iterator[tuple[int, Pairs, np.ndarray]]:
    """(environment index, its ``counts[index]`` points with one origin and scan each, their l (m))."""
    cache = GridCache(store, 1)
    split = SPLITS.index(store.manifest["split"])  # environment i of two splits: unrelated draws
    radius = store.spec.environments.robot_radius
    for index, count in counts.items():
        spec = replace(sampling, origins_per_environment=count, states_per_origin=1)
        sampler = PairSampler(store.spec.grid, radius, spec)
        environment = cache[index]
        pairs = sampler.sample(environment, np.random.default_rng([seed, 1 + split, index]))
        world = from_origin_frame(pairs.state.astype(np.float64), pairs.origin)
        yield index, pairs, signed_distance(world[:, :2], environment.obstacles, radius)


def score(
    net: OCRValueNetwork,
    store: GridStore,
    sampling: SamplingSpec,
    counts: Mapping[int, int],
    seed: int,
    chunk_points: int = 65_536,
    progress: bool = True,
    desc: str = "scoring",
) -> Scores:
    """Scores of ``counts[e]`` independent points in each environment ``e`` of ``store``.

    The points of environment ``e`` come from a generator seeded by (seed, split, e), so they are
    a pure function of the settings and two splits share no random numbers; about
    ``chunk_points`` network inputs exist at a time. The sampling's origin and state counts are
    ignored (one state per origin, ``counts`` origins).
    """
    total = sum(counts.values())
    if total < 1:
        raise ValueError(f"no points to score in {store.root}: counts {dict(counts)}")
    keys = ("predicted", "true", "environment", "origin", "state", "disturbance_bound", "clearance")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    pending: list[Pairs] = []

    def flush() -> None:
        state, dbar, lidar = (
            np.concatenate([getattr(p, key) for p in pending])
            for key in ("state", "disturbance_bound", "lidar")
        )
        parts["predicted"].append(predict(net, state, dbar, lidar))
        pending.clear()

    with tqdm(total=total, unit="pt", unit_scale=True, desc=desc, disable=not progress) as bar:
        for index, pairs, clearance in _draws(store, sampling, counts, seed):
            pending.append(pairs)
            parts["true"].append(pairs.value)
            parts["environment"].append(np.full(len(pairs.value), index, dtype=np.int64))
            parts["origin"].append(pairs.origin)
            parts["state"].append(pairs.state)
            parts["disturbance_bound"].append(pairs.disturbance_bound)
            parts["clearance"].append(clearance)
            if sum(len(p.value) for p in pending) >= chunk_points:
                flush()
            bar.update(len(pairs.value))
        if pending:
            flush()
    return Scores(*(np.concatenate(parts[k]) for k in keys))
