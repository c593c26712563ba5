"""V_psi and V on points drawn as the filter queries the network (SPEC section 7).

Points come from the validation split through the datamodule's own sampler (``data.pairs``):
origins in free space, their scans, and states within ``calib_radius`` of each origin. They are
drawn and scored in chunks, so N = 10^7 never holds 10^7 network inputs at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from data.pairs import GridCache, Pairs, PairSampler, SamplingSpec
from data.store import GridStore
from ocr_vn.siren import OCRValueNetwork


@dataclass(frozen=True)
class Scores:
    """The network's and the grid's value at N points.

    Attributes:
        predicted, true: (N,) float32 V_psi and V in m.
    """

    predicted: np.ndarray
    true: np.ndarray

    @property
    def scores(self) -> np.ndarray:
        """(N,) the paper's scores V_psi - V (m); positive means the network over-estimates safety."""
        return self.predicted - self.true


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
    predicted = np.empty(num_points, dtype=np.float32)
    true = np.empty(num_points, dtype=np.float32)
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
            predicted[filled : filled + take] = predict(net, state, dbar, lidar)
            true[filled : filled + take] = value
            filled += take
            bar.update(take)
    return Scores(predicted, true)
