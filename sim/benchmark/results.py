"""The benchmark's files, written by ``sim.benchmark.runner`` and read by ``sim.benchmark.report``.

Layout of the benchmark folder:

- ``settings.json``: ``BenchmarkSpec.stored()`` of the run that made the trials.
- ``trials/<difficulty>_<iiii>.csv``: one row per episode of one scene (``TRIAL_FIELDS``).
- ``trajectories/<difficulty>_<iiii>.npz``: the saved scenes' episodes (``write_trajectories``).
- ``oracle/<key>.npz``: the oracle's exact grids (``sim.filters.grids``), unless
  ``benchmark.oracle_dir`` keeps them elsewhere (by default ``artifacts/oracle``, shared by every
  benchmark folder).
- ``trials.csv``, ``summary.csv``, ``calibration_levels.json``: the aggregation's inputs to the
  report; ``report.md`` and the figures.

Every write is atomic (``ocr_vn.utils.atomic_write``); the npz files are read without
unpickling and checked against their checksum.
"""

from __future__ import annotations

import csv
import hashlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from data.store import CorruptFileError, read_arrays
from ocr_vn.utils import atomic_write, atomic_write_bytes

TRIAL_FIELDS = (
    "difficulty", "trial", "planner", "policy", "filter", "delta", "objective", "outcome", "duration",
    "v_bar", "r_bar", "q_bar", "stall", "first_intervention", "deviation", "clipped", "overspeed",
    "excess_speed", "contact_speed", "payload", "friction", "obstacle_speed", "drop_gap",
)  # fmt: skip
TEXT_FIELDS = ("difficulty", "planner", "policy", "filter", "objective", "outcome")
INTEGER_FIELDS = ("trial", "trials")
_LABELS = ("planner", "policy", "filter", "outcome")
_TRAJECTORY_KEYS = (
    "obstacles", "goal", "goal_radius", "planner", "policy", "filter", "delta", "outcome", "lengths",
    "poses", "active", "sha256",
)  # fmt: skip


def write_csv(path: Path, rows: list[dict[str, Any]], fields: tuple[str, ...] | list[str]) -> None:
    """``rows`` as CSV at ``path``, atomically (None is written as an empty cell)."""

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(fields))
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(path, write)


def read_csv(paths: list[Path]) -> list[dict[str, Any]]:
    """The rows of ``paths``, typed: text fields as str, counts as int, empty cells as None, the
    rest as float."""
    rows = []
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                rows.append({key: _typed(key, value) for key, value in row.items()})
    return rows


def _typed(key: str, value: str) -> Any:
    if key in TEXT_FIELDS:
        return value
    if value == "":
        return None
    return int(value) if key in INTEGER_FIELDS else float(value)


@dataclass(frozen=True)
class Trajectory:
    """One saved episode: its labels, ``poses`` (T, 3) float32 (m, m, rad) and ``active`` (T,) bool."""

    planner: str
    policy: str
    filter: str
    delta: float | None
    outcome: str
    poses: np.ndarray
    active: np.ndarray


@dataclass(frozen=True)
class SceneTrajectories:
    """A saved scene: obstacles (n, 3), goal (2,) and goal_radius (m), and its episodes."""

    obstacles: np.ndarray
    goal: np.ndarray
    goal_radius: float
    episodes: list[Trajectory]


def _checksum(poses: np.ndarray, active: np.ndarray, lengths: np.ndarray) -> str:
    digest = hashlib.sha256()
    for array in (poses, active, lengths):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def write_trajectories(path: Path, scene: SceneTrajectories) -> None:
    """Writes ``scene`` to ``path`` (npz) atomically: the episodes' poses and flags concatenated."""
    episodes = scene.episodes
    poses = np.concatenate([e.poses for e in episodes]).astype(np.float32).reshape(-1, 3)
    active = np.concatenate([e.active for e in episodes]).astype(bool)
    lengths = np.array([len(e.poses) for e in episodes], dtype=np.int64)
    arrays = {
        "obstacles": np.asarray(scene.obstacles, dtype=np.float64),
        "goal": np.asarray(scene.goal, dtype=np.float64),
        "goal_radius": np.array(float(scene.goal_radius)),
        **{key: np.array([getattr(e, key) for e in episodes], dtype=str) for key in _LABELS},
        "delta": np.array([np.nan if e.delta is None else e.delta for e in episodes], dtype=np.float64),
        "lengths": lengths,
        "poses": poses,
        "active": active,
        "sha256": np.array(_checksum(poses, active, lengths)),
    }
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def read_trajectories(path: Path) -> SceneTrajectories:
    """Reads and verifies a ``write_trajectories`` file.

    Raises:
        CorruptFileError: the file is unreadable, lacks a key or fails its checksum.
    """
    arrays = read_arrays(path, _TRAJECTORY_KEYS)
    lengths, poses, active = arrays["lengths"], arrays["poses"], arrays["active"]
    if _checksum(poses, active, lengths) != str(arrays["sha256"]) or int(lengths.sum()) != len(poses):
        raise CorruptFileError(f"{path}: trajectory checksum mismatch")
    ends = np.cumsum(lengths)
    episodes = [
        Trajectory(
            str(arrays["planner"][i]),
            str(arrays["policy"][i]),
            str(arrays["filter"][i]),
            None if np.isnan(arrays["delta"][i]) else float(arrays["delta"][i]),
            str(arrays["outcome"][i]),
            poses[end - length : end],
            active[end - length : end],
        )
        for i, (end, length) in enumerate(zip(ends, lengths, strict=True))
    ]
    return SceneTrajectories(arrays["obstacles"], arrays["goal"], float(arrays["goal_radius"]), episodes)
