"""Validated, frozen settings of data generation (docs/data.md).

Each dataclass checks itself in ``__post_init__`` so that a bad configuration fails with an
error naming the value and the expected range before any solve starts.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from ocr_vn.spec import ControlBox, DeploymentSpec, LidarSpec

ACCURACIES = ("low", "medium", "high", "very_high")


def _interval(name: str, value: Sequence[float], lower: float = -math.inf) -> tuple[float, float]:
    """Checks a closed interval [lo, hi] with lower <= lo <= hi < inf."""
    if len(value) != 2:
        raise ValueError(f"{name} must be a [low, high] pair, got {list(value)}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got [{lo}, {hi}]")
    if lo > hi:
        raise ValueError(f"{name} is reversed: low {lo} > high {hi}")
    if lo < lower:
        raise ValueError(f"{name} must lie in [{lower}, inf), got [{lo}, {hi}]")
    return lo, hi


@dataclass(frozen=True)
class GridSpec:
    """A hj_reachability state grid over (px, py, theta).

    Attributes:
        lo, hi: domain corners (m, m, rad). A periodic axis excludes ``hi``, others include it.
        shape: nodes per axis.
        periodic_dims: indices of periodic axes (theta is axis 2).
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    shape: tuple[int, int, int]
    periodic_dims: tuple[int, ...] = (2,)

    def __post_init__(self) -> None:
        for name in ("lo", "hi", "shape"):
            if len(getattr(self, name)) != 3:
                raise ValueError(
                    f"grid.{name} must have 3 entries (px, py, theta), got {getattr(self, name)}"
                )
        object.__setattr__(self, "lo", tuple(float(v) for v in self.lo))
        object.__setattr__(self, "hi", tuple(float(v) for v in self.hi))
        object.__setattr__(self, "shape", tuple(int(v) for v in self.shape))
        object.__setattr__(self, "periodic_dims", tuple(int(v) for v in self.periodic_dims))
        for axis, (lo, hi, n) in enumerate(zip(self.lo, self.hi, self.shape, strict=True)):
            if n < 3:
                raise ValueError(f"grid.shape[{axis}] must be at least 3 nodes, got {n}")
            if not lo < hi:
                raise ValueError(f"grid axis {axis} is empty or reversed: lo {lo} >= hi {hi}")
        if any(d not in (0, 1, 2) for d in self.periodic_dims):
            raise ValueError(f"grid.periodic_dims must be axes in (0, 1, 2), got {list(self.periodic_dims)}")
        if 2 in self.periodic_dims and not math.isclose(self.hi[2] - self.lo[2], 2 * math.pi, rel_tol=1e-9):
            raise ValueError(
                f"grid axis 2 (theta) is periodic and must span 2 pi, got [{self.lo[2]}, {self.hi[2]})"
            )

    def coordinate_vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Node coordinates per axis, in hj_reachability's convention, float64."""
        return tuple(
            np.linspace(lo, hi, n, endpoint=axis not in self.periodic_dims)
            for axis, (lo, hi, n) in enumerate(zip(self.lo, self.hi, self.shape, strict=True))
        )

    def spacings(self) -> np.ndarray:
        """Node spacing per axis (3,), in m, m, rad (read-only: made once per grid, since every
        interpolation asks for it)."""
        return _spacings(self)

    def states(self) -> np.ndarray:
        """All grid states (Nx, Ny, Ntheta, 3), float64."""
        return np.stack(np.meshgrid(*self.coordinate_vectors(), indexing="ij"), axis=-1)


@functools.lru_cache(maxsize=16)
def _spacings(grid: GridSpec) -> np.ndarray:
    spacings = np.array([c[1] - c[0] for c in grid.coordinate_vectors()])
    spacings.flags.writeable = False
    return spacings


@dataclass(frozen=True)
class EnvironmentRanges:
    """Sampling ranges of random environments (docs/data.md).

    Attributes:
        num_obstacles: inclusive range of the obstacle count.
        obstacle_radius: range of obstacle radii (m).
        obstacle_center: range of each centre coordinate (m), the same for x and y.
        dbar_xy: range of the position disturbance bound (m/s).
        dbar_theta: range of the heading disturbance bound (rad/s).
        robot_radius: radius of the robot's disc (m).
    """

    num_obstacles: tuple[int, int] = (1, 10)
    obstacle_radius: tuple[float, float] = (0.1, 1.0)
    obstacle_center: tuple[float, float] = (-5.0, 5.0)
    dbar_xy: tuple[float, float] = (0.0, 1.0)
    dbar_theta: tuple[float, float] = (0.0, 2.0)
    robot_radius: float = 0.3

    def __post_init__(self) -> None:
        lo, hi = _interval("environments.num_obstacles", self.num_obstacles, lower=1)
        if lo != int(lo) or hi != int(hi):
            raise ValueError(f"environments.num_obstacles must be integers, got {list(self.num_obstacles)}")
        object.__setattr__(self, "num_obstacles", (int(lo), int(hi)))
        lo, hi = _interval("environments.obstacle_radius", self.obstacle_radius, lower=0)
        if lo <= 0:
            raise ValueError(f"environments.obstacle_radius must be positive, got [{lo}, {hi}]")
        object.__setattr__(self, "obstacle_radius", (lo, hi))
        center = _interval("environments.obstacle_center", self.obstacle_center)
        object.__setattr__(self, "obstacle_center", center)
        # the disturbance bounds enter the Hamiltonian as -dbar * |p|: a negative bound would make
        # the disturbance help the robot, which the dynamics cannot represent
        object.__setattr__(self, "dbar_xy", _interval("environments.dbar_xy", self.dbar_xy, lower=0))
        object.__setattr__(self, "dbar_theta", _interval("environments.dbar_theta", self.dbar_theta, lower=0))
        radius = float(self.robot_radius)
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"environments.robot_radius must be a positive length in m, got {radius}")
        object.__setattr__(self, "robot_radius", radius)


@dataclass(frozen=True)
class SolverSpec:
    """The BRT solve (docs/data.md).

    Attributes:
        accuracy: one of ``ACCURACIES`` (hj_reachability's upwind scheme and time integrator).
        horizon: T in s; the stored value is V(x, -T).
        convergence_window: the last part of the solve (s) over which the residual change of V is
            recorded, to show where V at T has not converged.
    """

    accuracy: str = "medium"
    horizon: float = 2.0
    convergence_window: float = 0.5

    def __post_init__(self) -> None:
        if self.accuracy not in ACCURACIES:
            raise ValueError(f"solver.accuracy must be one of {ACCURACIES}, got {self.accuracy!r}")
        horizon, window = float(self.horizon), float(self.convergence_window)
        if not (math.isfinite(horizon) and horizon > 0):
            raise ValueError(f"solver.horizon must be a positive time in s, got {horizon}")
        if not 0 < window < horizon:
            raise ValueError(f"solver.convergence_window must lie in (0, horizon={horizon}) s, got {window}")
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "convergence_window", window)


@dataclass(frozen=True)
class GenerationSpec:
    """Everything that determines a grid store's contents, except the environment counts."""

    grid: GridSpec
    controls: ControlBox
    environments: EnvironmentRanges
    solver: SolverSpec
    seed: int

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> GenerationSpec:
        """Builds and validates the spec from the ``generate`` stage's config."""
        return cls(
            grid=GridSpec(**_plain(cfg["grid"])),
            controls=ControlBox(**_plain(cfg["dynamics"])),
            environments=EnvironmentRanges(**_plain(cfg["environments"])),
            solver=SolverSpec(**_plain(cfg["solver"])),
            seed=int(cfg["seed"]),
        )

    @classmethod
    def from_manifest(cls, manifest: Mapping[str, Any]) -> GenerationSpec:
        """Rebuilds the spec that a store's manifest records."""
        return cls(
            grid=GridSpec(**manifest["grid"]),
            controls=ControlBox(**manifest["dynamics"]),
            environments=EnvironmentRanges(**manifest["environments"]),
            solver=SolverSpec(**manifest["solver"]),
            seed=int(manifest["seed"]),
        )

    def deployment_spec(self, lidar: LidarSpec, query_radius: float) -> DeploymentSpec:
        """The contract of a network trained on this data with ``lidar`` scans and states within
        ``query_radius`` of each scan's origin (uncalibrated)."""
        ranges = self.environments
        return DeploymentSpec(
            lidar=lidar,
            control=self.controls,
            disturbance_lo=(ranges.dbar_xy[0], ranges.dbar_theta[0]),
            disturbance_hi=(ranges.dbar_xy[1], ranges.dbar_theta[1]),
            robot_radius=ranges.robot_radius,
            query_radius=query_radius,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, with the manifest's key names."""
        return {
            "grid": _lists(asdict(self.grid)),
            "dynamics": _lists(asdict(self.controls)),
            "environments": _lists(asdict(self.environments)),
            "solver": asdict(self.solver),
            "seed": self.seed,
        }


def _plain(node: Any) -> dict[str, Any]:
    """A config node (OmegaConf or dict) as a plain dict of plain values."""
    if OmegaConf.is_config(node):
        return OmegaConf.to_container(node, resolve=True)
    return dict(node)


def _lists(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
