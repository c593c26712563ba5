"""The deployment contract between training, calibration, export and the robot (docs/concepts.md).

One typed, numpy-only description of what the value network reads and what its margin means:
the LiDAR, the control box of the dynamics the values were solved for, the disturbance-bound
ranges seen in training, the robot radius, the query region the network is valid on, and, once
calibrated, the calibration that produced the deployed delta. The datamodule writes it, the
checkpoint stores it, calibration and export check it against their data, the ONNX metadata
carries it, and ``ValueFunction`` and the simulator read it. ``to_dict``/``from_dict`` give the
JSON form, with a version number; a mismatch is one ``SpecMismatchError`` naming every field.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from ocr_vn.utils import check_integer, flatten

VERSION = 1
# the calibration statistics of docs/calibration.md (calibration.score=); each bounds its own event
SCORES = ("paper", "clipped", "joint", "conditional")


class SpecError(ValueError):
    """A contract that is missing, of another version, or malformed."""


class SpecMismatchError(ValueError):
    """Two stages that disagree on the contract; the message names every differing field."""


@functools.lru_cache(maxsize=8)
def _bearings(num_rays: int) -> np.ndarray:
    """``LidarSpec.bearings``, made once per ray count (a control step asks for it several times)."""
    bearings = np.linspace(-np.pi, np.pi, num_rays, endpoint=False)
    bearings.flags.writeable = False
    return bearings


@dataclass(frozen=True)
class LidarSpec:
    """A planar LiDAR (docs/data.md).

    Attributes:
        num_rays: rays per scan, at bearings heading + linspace(-pi, pi, num_rays, endpoint=False).
        min_range, max_range: readings are clipped to [min_range, max_range] m; a ray that hits
            nothing reads max_range.
        mounting_offset: sensor position (x forward, y left) in the body frame, m.
    """

    num_rays: int = 100
    min_range: float = 0.2
    max_range: float = 10.0
    mounting_offset: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if isinstance(self.num_rays, bool) or int(self.num_rays) != self.num_rays or self.num_rays < 3:
            raise ValueError(f"lidar.num_rays must be an integer >= 3, got {self.num_rays}")
        if not 0 <= self.min_range < self.max_range < np.inf:
            raise ValueError(
                f"lidar ranges must satisfy 0 <= min_range < max_range < inf, got "
                f"[{self.min_range}, {self.max_range}]"
            )
        if len(self.mounting_offset) != 2:
            raise ValueError(f"lidar.mounting_offset must be (x, y) in m, got {self.mounting_offset}")
        object.__setattr__(self, "num_rays", int(self.num_rays))
        object.__setattr__(self, "min_range", float(self.min_range))
        object.__setattr__(self, "max_range", float(self.max_range))
        object.__setattr__(self, "mounting_offset", tuple(float(v) for v in self.mounting_offset))

    def bearings(self) -> np.ndarray:
        """Ray bearings relative to the heading (num_rays,), rad (read-only: one array per ray count)."""
        return _bearings(self.num_rays)

    def sensor_positions(self, poses: np.ndarray) -> np.ndarray:
        """Sensor positions (..., 2) of robot poses (..., 3)."""
        poses = np.asarray(poses, dtype=np.float64)
        c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
        x, y = self.mounting_offset
        return poses[..., :2] + np.stack([c * x - s * y, s * x + c * y], axis=-1)


@dataclass(frozen=True)
class ControlBox:
    """The twist box of the reduced-order model (paper eq. 10): v in m/s, w in rad/s."""

    v: tuple[float, float] = (0.0, 2.0)
    w: tuple[float, float] = (-2.0, 2.0)

    def __post_init__(self) -> None:
        for name in ("v", "w"):
            interval = getattr(self, name)
            if len(interval) != 2:
                raise ValueError(f"control box {name} must be a [low, high] pair, got {list(interval)}")
            lo, hi = float(interval[0]), float(interval[1])
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ValueError(
                    f"control box {name} must be a finite [low, high] with low <= high, got {[lo, hi]}"
                )
            object.__setattr__(self, name, (lo, hi))

    @property
    def lo(self) -> np.ndarray:
        """(2,) the lower corner (v_min, w_min)."""
        return np.array([self.v[0], self.w[0]])

    @property
    def hi(self) -> np.ndarray:
        """(2,) the upper corner (v_max, w_max)."""
        return np.array([self.v[1], self.w[1]])

    def contains(self, other: ControlBox) -> bool:
        """Whether ``other`` lies inside this box."""
        return bool(np.all(other.lo >= self.lo - 1e-9) and np.all(other.hi <= self.hi + 1e-9))


@dataclass(frozen=True)
class CalibrationSpec:
    """Where the deployed delta comes from (paper Theorem 1; docs/calibration.md).

    Attributes:
        score: the statistic, one of ``SCORES``.
        distribution: how the N points were drawn (e.g. "uniform_free", "near_obstacles").
        num_points: N, the points the statistic's order statistic is taken over.
        beta: the confidence parameter (the guarantee holds with probability 1 - beta).
        eps: the violation rate of the deployed level.
        delta: the deployed level (m).
        calib_radius: states lie within this distance (m) of their scan's origin.
        levels: ((eps, delta), ...) of this statistic for every tabulated eps.
        num_environments: the calibration environments the points were drawn from (None: not
            recorded).
        interval: (lo, hi) m, the bootstrap interval of delta over those environments (None: not
            recorded).
    """

    score: str
    distribution: str
    num_points: int
    beta: float
    eps: float
    delta: float
    calib_radius: float
    levels: tuple[tuple[float, float], ...] = ()
    num_environments: int | None = None
    interval: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.score not in SCORES:
            raise ValueError(f"calibration score {self.score!r} not found; available: {SCORES}")
        check_integer("calibration num_points", self.num_points)
        for name in ("beta", "eps"):
            if not 0 < float(getattr(self, name)) < 1:
                raise ValueError(f"calibration {name} must lie in (0, 1), got {getattr(self, name)}")
        if not np.isfinite(self.delta):
            raise ValueError(f"calibration delta must be finite, got {self.delta}")
        object.__setattr__(self, "levels", tuple((float(e), float(d)) for e, d in self.levels))
        if self.num_environments is not None:
            check_integer("calibration num_environments", self.num_environments)
        if self.interval is not None:
            lo, hi = (float(v) for v in self.interval)
            if not lo <= hi:
                raise ValueError(f"calibration interval must be (lo, hi) with lo <= hi, got {self.interval}")
            object.__setattr__(self, "interval", (lo, hi))


@dataclass(frozen=True)
class DeploymentSpec:
    """What the network reads and how far it may be trusted.

    Attributes:
        lidar: the sensor the network was trained for.
        control: the control box the ground-truth values were solved for.
        disturbance_lo, disturbance_hi: (dbar_xy m/s, dbar_theta rad/s) range seen in training.
        robot_radius: the disc the failure function was computed for (m).
        query_radius: the network is valid for x_r within this distance (m) of the scan's origin.
        calibration: the deployed delta's description; None before calibration.
        version: the contract's version; files of another version are refused.
    """

    lidar: LidarSpec = field(default_factory=LidarSpec)
    control: ControlBox = field(default_factory=ControlBox)
    disturbance_lo: tuple[float, float] = (0.0, 0.0)
    disturbance_hi: tuple[float, float] = (1.0, 2.0)
    robot_radius: float = 0.3
    query_radius: float = 1.0
    calibration: CalibrationSpec | None = None
    version: int = VERSION

    def __post_init__(self) -> None:
        lo = tuple(float(v) for v in self.disturbance_lo)
        hi = tuple(float(v) for v in self.disturbance_hi)
        if len(lo) != 2 or len(hi) != 2 or not all(0 <= a <= b for a, b in zip(lo, hi, strict=True)):
            raise ValueError(
                f"disturbance range must be 0 <= lo <= hi for (dbar_xy, dbar_theta), got {lo} .. {hi}"
            )
        object.__setattr__(self, "disturbance_lo", lo)
        object.__setattr__(self, "disturbance_hi", hi)
        for name in ("robot_radius", "query_radius"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive length in m, got {value}")
            object.__setattr__(self, name, value)

    @property
    def delta(self) -> float | None:
        """The deployed level (m), None when uncalibrated."""
        return None if self.calibration is None else self.calibration.delta

    def with_calibration(self, calibration: CalibrationSpec | None) -> DeploymentSpec:
        return replace(self, calibration=calibration)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (tuples as lists)."""
        return _lists(asdict(self))

    @classmethod
    def from_dict(cls, values: Any, source: str = "the file") -> DeploymentSpec:
        """The spec of a ``to_dict`` form.

        Raises:
            SpecError: no version (a file written before this contract), another version, or a
                malformed entry; the message says how to rewrite ``source``.
        """
        redo = "retrain with `make train` (or rerun `make calibrate export` on a current checkpoint)"
        if not isinstance(values, Mapping) or "version" not in values:
            raise SpecError(f"{source} has no deployment contract version: it predates ocr_vn.spec; {redo}")
        if values["version"] != VERSION:
            raise SpecError(
                f"{source} has deployment contract version {values['version']}, this code reads "
                f"{VERSION}; {redo}"
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise SpecError(f"{source}: unknown deployment contract fields {unknown}")
        try:
            calibration = values.get("calibration")
            return cls(
                lidar=LidarSpec(**values["lidar"]),
                control=ControlBox(**values["control"]),
                disturbance_lo=tuple(values["disturbance_lo"]),
                disturbance_hi=tuple(values["disturbance_hi"]),
                robot_radius=values["robot_radius"],
                query_radius=values["query_radius"],
                calibration=None if calibration is None else CalibrationSpec(**calibration),
                version=values["version"],
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SpecError(f"{source}: malformed deployment contract: {err}") from err

    def differences(self, other: DeploymentSpec, calibration: bool = False) -> list[str]:
        """``field: this != other`` for every differing field (flattened; calibration only on request)."""
        mine, theirs = flatten(self.to_dict()), flatten(other.to_dict())
        keys = sorted(set(mine) | set(theirs))
        if not calibration:
            keys = [k for k in keys if not k.startswith("calibration")]
        return [f"{k}: {mine.get(k)!r} != {theirs.get(k)!r}" for k in keys if mine.get(k) != theirs.get(k)]

    def require_match(self, other: DeploymentSpec, this: str, that: str, calibration: bool = False) -> None:
        """Raises ``SpecMismatchError`` naming every field where ``this`` and ``that`` disagree."""
        differences = self.differences(other, calibration)
        if differences:
            raise SpecMismatchError(
                f"{this} and {that} disagree on the deployment contract: {'; '.join(differences)}"
            )


def _lists(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_lists(v) for v in value]
    return value
