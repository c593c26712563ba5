"""Small helpers shared by every stage and the robot-side runtime (standard library and numpy;
``wilson_interval`` imports scipy when called, which the robot never does)."""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def wrap_angle(theta: Any) -> Any:
    """Angles wrapped to [-pi, pi) (every stored angle is), same shape; floats stay floats."""
    if isinstance(theta, float | int):
        return (theta + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(theta) + np.pi) % (2 * np.pi) - np.pi


def rotate(vectors: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """R(angle) @ v for vectors (..., 2) and angles broadcastable to (...)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def to_origin_frame(states: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """World states (..., 3) in the frame of origin poses (..., 3).

    p_r = R(-theta_o) (p - p_o), theta_r = wrap(theta - theta_o). One state in one origin's frame,
    both (3,), takes scalar math (a control step's case: a fifth of the array path's time).
    """
    states, origins = np.asarray(states), np.asarray(origins)
    if states.shape == origins.shape == (3,):
        x, y, theta = states.tolist()
        ox, oy, otheta = origins.tolist()
        c, s = math.cos(otheta), math.sin(otheta)
        dx, dy = x - ox, y - oy
        return np.array([c * dx + s * dy, c * dy - s * dx, wrap_angle(theta - otheta)])
    position = rotate(states[..., :2] - origins[..., :2], -origins[..., 2])
    return np.concatenate([position, wrap_angle(states[..., 2] - origins[..., 2])[..., None]], axis=-1)


def check_integer(name: str, value: Any, least: int = 1) -> int:
    """``value`` as an int, or a ValueError naming ``name`` when it is not an integer >= ``least``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer | float) or int(value) != value:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    if value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


def atomic_write(path: Path | str, write: Callable[[Path], None]) -> Path:
    """Writes a file whole or not at all: ``write(tmp)`` fills a temporary name, fsynced, then renamed.

    The temporary name carries the process id, so parallel writers of one folder never share one;
    a crash leaves only a hidden ``.tmp`` file that no reader looks at.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path | str, text: str) -> Path:
    """``atomic_write`` of a text file."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_bytes(path: Path | str, payload: bytes) -> Path:
    """``atomic_write`` of a binary file."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(payload))


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate, scipy's ((0, 1) for no trials)."""
    if trials == 0:
        return (0.0, 1.0)
    # imported here: the robot runtime imports this module and has no scipy
    from scipy.stats import binomtest

    interval = binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return (float(interval.low), float(interval.high))


def flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as one level of dotted keys: {"a": {"b": 1}} -> {"a.b": 1}."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def file_sha256(path: Path | str) -> str:
    """SHA-256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
