"""Training pairs ((x_r, dbar, scan), V, grad V) from one solved environment (docs/data.md).

For an environment the sampler draws origins ("egos") in free space, renders the scan at each,
and labels states near each origin that the scan sees, with V and grad V from the grid expressed
in the origin's frame. Everything is a pure function of the environment and the random generator.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from data.failure import signed_distance
from data.fields import in_bounds, interpolate, value_and_gradient
from data.geometry import LidarSpec, gradient_to_origin_frame, render_scan, to_origin_frame, visible
from data.settings import GridSpec
from data.store import EnvironmentGrid, GridStore
from ocr_vn.utils import check_integer


@dataclass(frozen=True)
class SamplingSpec:
    """How pairs are drawn around origins (paper section V-A2).

    Attributes:
        origins_per_environment: O origins per environment and batch.
        states_per_origin: S labelled states per origin.
        ego_radius: origins have |px|, |py| < ego_radius (m).
        rel_radius: states lie within rel_radius (m) of their origin.
        lidar: the sensor whose scan the network reads.
        max_tries: rejection rounds before an origin or its states count as impossible to draw.
        near_fraction: the share of origins drawn near obstacles, with clearance l in
            (0, near_distance), where the value changes sign and the filter decides; the rest are
            uniform in free space (paper: 0).
        near_distance: m, the clearance below which an origin counts as near.
    """

    origins_per_environment: int = 10
    states_per_origin: int = 500
    ego_radius: float = 4.0
    rel_radius: float = 1.0
    lidar: LidarSpec = field(default_factory=LidarSpec)
    max_tries: int = 50
    near_fraction: float = 0.0
    near_distance: float = 1.0

    def __post_init__(self) -> None:
        for name in ("origins_per_environment", "states_per_origin", "max_tries"):
            object.__setattr__(self, name, check_integer(f"sampling.{name}", getattr(self, name)))
        if not 0 <= float(self.near_fraction) <= 1:
            raise ValueError(f"sampling.near_fraction must lie in [0, 1], got {self.near_fraction}")
        for name in ("ego_radius", "rel_radius", "near_distance"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"sampling.{name} must be a positive length in m, got {value}")
            object.__setattr__(self, name, value)

    @property
    def pairs_per_environment(self) -> int:
        return self.origins_per_environment * self.states_per_origin


@dataclass(frozen=True)
class PreparedEnvironment:
    """An environment ready for sampling: its (Nx, Ny, Ntheta, 4) value-and-gradient field."""

    index: int
    obstacles: np.ndarray
    disturbance_bound: np.ndarray
    field: np.ndarray

    @classmethod
    def from_grid(cls, grid: EnvironmentGrid, spec: GridSpec) -> PreparedEnvironment:
        return cls(grid.index, grid.obstacles, grid.disturbance_bound, value_and_gradient(grid.value, spec))


class GridCache:
    """The most recently used environments of a store, prepared for sampling.

    Args:
        store: the split to read.
        capacity: how many prepared environments to keep (each is 4 float32 values per node).
    """

    def __init__(self, store: GridStore, capacity: int):
        self.store = store
        self.capacity = capacity
        self._entries: OrderedDict[int, PreparedEnvironment] = OrderedDict()

    def __getitem__(self, index: int) -> PreparedEnvironment:
        if index in self._entries:
            self._entries.move_to_end(index)
            return self._entries[index]
        prepared = PreparedEnvironment.from_grid(self.store.load(index), self.store.spec.grid)
        self._entries[index] = prepared
        if len(self._entries) > self.capacity:
            self._entries.popitem(last=False)
        return prepared

    def __len__(self) -> int:
        return len(self._entries)


@dataclass(frozen=True)
class Pairs:
    """P = O * S training pairs, float32, in the origin frames (docs/data.md).

    Attributes:
        state: (P, 3) x_r = (px, py, theta) relative to the origin (m, m, rad).
        disturbance_bound: (P, 2) (dbar_xy m/s, dbar_theta rad/s).
        lidar: (P, num_rays) the origin's scan (m).
        value: (P,) V (m).
        grad: (P, 3) dV/dx_r.
        origin: (O, 3) world poses of the origins; pair p belongs to origin p // S.
    """

    state: np.ndarray
    disturbance_bound: np.ndarray
    lidar: np.ndarray
    value: np.ndarray
    grad: np.ndarray
    origin: np.ndarray


class PairSampler:
    """Draws pairs from environments on one grid.

    Args:
        grid: the grid the environments were solved on.
        robot_radius: the robot's radius (m); origins keep l > 0.
        spec: the sampling settings.
    """

    def __init__(self, grid: GridSpec, robot_radius: float, spec: SamplingSpec):
        self.grid = grid
        self.robot_radius = robot_radius
        self.spec = spec

    def sample_origins(self, environment: PreparedEnvironment, rng: np.random.Generator) -> np.ndarray:
        """(O, 3) origin poses with |px|, |py| < ego_radius and l > 0, theta uniform.

        A share ``near_fraction`` of them is drawn near the obstacles: an obstacle at random, a
        bearing uniform around it and a clearance uniform in (0, near_distance), kept when it lies in
        the ego square and outside every obstacle. Where the square holds too few such positions
        (obstacles only at its edge), the rest of that share is drawn like the others.

        Raises:
            ValueError: when max_tries rounds find too few free origins, naming the environment.
        """
        count = self.spec.origins_per_environment
        near = int(round(self.spec.near_fraction * count))
        free = self._draw_free(environment, rng, count - near)
        close = self._draw_near(environment, rng, near)
        if len(close) < near:
            close = np.concatenate([close, self._draw_free(environment, rng, near - len(close))])
        theta = rng.uniform(-np.pi, np.pi, size=(count, 1))
        return np.hstack([np.concatenate([free, close]), theta])

    def _draw_free(
        self, environment: PreparedEnvironment, rng: np.random.Generator, count: int
    ) -> np.ndarray:
        """(count, 2) positions uniform over the free part of the ego square, by rejection."""
        radius = self.spec.ego_radius
        found = np.empty((0, 2))
        if count == 0:
            return found
        for _ in range(self.spec.max_tries):
            candidates = rng.uniform(-radius, radius, size=(4 * count, 2))
            free = signed_distance(candidates, environment.obstacles, self.robot_radius) > 0
            found = np.concatenate([found, candidates[free]])[:count]
            if len(found) == count:
                return found
        raise ValueError(
            f"environment {environment.index}: found only {len(found)} of {count} free origins within "
            f"|px|, |py| < sampling.ego_radius={radius} m in {self.spec.max_tries} tries; the obstacles "
            f"cover almost all of that square"
        )

    def _draw_near(
        self, environment: PreparedEnvironment, rng: np.random.Generator, count: int
    ) -> np.ndarray:
        """Up to ``count`` positions (k, 2) with clearance in (0, near_distance) inside the ego square."""
        obstacles = environment.obstacles
        found = np.empty((0, 2))
        if count == 0 or len(obstacles) == 0:
            return found
        for _ in range(self.spec.max_tries):
            chosen = obstacles[rng.integers(len(obstacles), size=4 * count)]
            bearing = rng.uniform(-np.pi, np.pi, 4 * count)
            reach = chosen[:, 2] + self.robot_radius + self.spec.near_distance * rng.random(4 * count)
            candidates = chosen[:, :2] + reach[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
            clearance = signed_distance(candidates, obstacles, self.robot_radius)
            keep = (clearance > 0) & np.all(np.abs(candidates) < self.spec.ego_radius, axis=1)
            found = np.concatenate([found, candidates[keep]])[:count]
            if len(found) == count:
                break
        return found

    def sample_states(
        self,
        environment: PreparedEnvironment,
        origins: np.ndarray,
        scans: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """(O, S, 3) world states within rel_radius of each origin that its scan sees.

        Positions are uniform over the visible part of the disc, theta uniform; states outside the
        grid are never returned. Only obstacles that reach into an origin's disc can hide a state,
        so each origin's visibility test looks at those alone.

        Raises:
            ValueError: when an origin sees too few states in max_tries rounds, naming it.
        """
        per_origin, rel_radius = self.spec.states_per_origin, self.spec.rel_radius
        reach = rel_radius + float(np.hypot(*self.spec.lidar.mounting_offset))
        states = np.empty((len(origins), per_origin, 3))
        for o, origin in enumerate(origins):
            gap = np.hypot(*(environment.obstacles[:, :2] - origin[:2]).T) - environment.obstacles[:, 2]
            nearby = environment.obstacles[gap < reach]
            filled = 0
            for _ in range(self.spec.max_tries):
                # a few more candidates than needed: most of the disc is usually in view
                count = int(1.25 * (per_origin - filled)) + 16
                radius = rel_radius * np.sqrt(rng.random(count))
                angle = rng.uniform(-np.pi, np.pi, count)
                candidates = np.column_stack(
                    [
                        origin[0] + radius * np.cos(angle),
                        origin[1] + radius * np.sin(angle),
                        rng.uniform(-np.pi, np.pi, count),
                    ]
                )
                ok = in_bounds(self.grid, candidates)
                ok &= visible(
                    origin[None], scans[o : o + 1], candidates[None, :, :2], nearby, self.spec.lidar
                )[0]
                take = candidates[ok][: per_origin - filled]
                states[o, filled : filled + len(take)] = take
                filled += len(take)
                if filled == per_origin:
                    break
            else:
                raise ValueError(
                    f"environment {environment.index}: origin {origin.tolist()} sees only {filled} of "
                    f"{per_origin} states within sampling.rel_radius={rel_radius} m in "
                    f"{self.spec.max_tries} tries"
                )
        return states

    def sample(self, environment: PreparedEnvironment, rng: np.random.Generator) -> Pairs:
        """O * S pairs of one environment."""
        origins = self.sample_origins(environment, rng)
        scans = render_scan(origins, environment.obstacles, self.spec.lidar)
        return self.label(environment, origins, scans, self.sample_states(environment, origins, scans, rng))

    def label(
        self, environment: PreparedEnvironment, origins: np.ndarray, scans: np.ndarray, states: np.ndarray
    ) -> Pairs:
        """Pairs of world states (O, S, 3) seen from origins (O, 3) with their scans (O, R)."""
        count, per_origin = states.shape[:2]
        labels = interpolate(environment.field, self.grid, states.reshape(-1, 3))
        origin_of_pair = np.repeat(origins, per_origin, axis=0)
        return Pairs(
            state=to_origin_frame(states.reshape(-1, 3), origin_of_pair).astype(np.float32),
            disturbance_bound=np.broadcast_to(
                environment.disturbance_bound.astype(np.float32), (count * per_origin, 2)
            ),
            lidar=np.repeat(scans.astype(np.float32), per_origin, axis=0),
            value=labels[:, 0],
            grad=gradient_to_origin_frame(labels[:, 1:], origin_of_pair[:, 2]).astype(np.float32),
            origin=origins,
        )
