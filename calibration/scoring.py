"""Conformal scores s = V_psi - V on points drawn as the filter queries the network (SPEC section 7).

Points come from the validation split through the datamodule's own sampler (``data.pairs``):
origins in free space, their scans, and states within ``calib_radius`` of each origin. They are
drawn and scored in chunks, so N = 10^7 never holds 10^7 network inputs at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from data.datamodule import GridCache
from data.pairs import Pairs, PairSampler, SamplingSpec
from data.store import GridStore
from ocr_vn.siren import OCRValueNetwork


@dataclass(frozen=True)
class Scores:
    """N conformal scores and a subsample of the values behind them.

    Attributes:
        scores: (N,) float32 V_psi - V in m; positive means the network over-estimates safety.
        predicted, true: (M,) float32 V_psi and V of the first M points (for plots), m.
    """

    scores: np.ndarray
    predicted: np.ndarray
    true: np.ndarray


def predict(
    net: OCRValueNetwork, state: np.ndarray, disturbance_bound: np.ndarray, lidar: np.ndarray
) -> np.ndarray:
    """V_psi (P,) in m for float32 inputs (P, 3), (P, 2), (P, num_rays), forward only."""
    with torch.no_grad():
        return net(
            torch.from_numpy(state), torch.from_numpy(disturbance_bound), torch.from_numpy(lidar)
        ).numpy()


def score(
    net: OCRValueNetwork,
    store: GridStore,
    sampling: SamplingSpec,
    num_points: int,
    seed: int,
    chunk_points: int = 65_536,
    keep: int = 20_000,
    cache_size: int = 64,
    progress: bool = True,
) -> Scores:
    """Scores of ``num_points`` points, drawn environment by environment in a fixed order.

    Draw j uses environment j mod (split size) with a generator seeded by (seed, j), so the
    points are a pure function of the settings; about ``chunk_points`` inputs exist at a time.
    """
    if len(store) == 0:
        raise ValueError(f"the validation split at {store.root} holds no environments")
    sampler = PairSampler(store.spec.grid, store.spec.environments.robot_radius, sampling)
    cache = GridCache(store, cache_size)
    scores = np.empty(num_points, dtype=np.float32)
    predicted, true = [], []
    filled, draw = 0, 0
    with tqdm(total=num_points, unit="pt", unit_scale=True, desc="scoring", disable=not progress) as bar:
        while filled < num_points:
            chunk: list[Pairs] = []
            while sum(len(p.value) for p in chunk) < min(chunk_points, num_points - filled):
                environment = cache[store.indices[draw % len(store)]]
                chunk.append(sampler.sample(environment, np.random.default_rng([seed, draw])))
                draw += 1
            take = min(sum(len(p.value) for p in chunk), num_points - filled)
            state, dbar, lidar, value = (
                np.concatenate([getattr(p, key) for p in chunk])[:take]
                for key in ("state", "disturbance_bound", "lidar", "value")
            )
            values = predict(net, state, dbar, lidar)
            scores[filled : filled + take] = values - value
            kept = max(0, min(take, keep - filled))
            predicted.append(values[:kept])
            true.append(value[:kept])
            filled += take
            bar.update(take)
    return Scores(scores, np.concatenate(predicted), np.concatenate(true))
