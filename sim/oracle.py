"""The oracle: OCR's filter on the exact value of the true scene instead of the network.

``ExactValue`` answers ``SafetyFilter``'s value-function call from an exact grid of the scene's
true obstacles, queried at the true pose, so that the oracle runs the runtime's own filter (its
estimator, objective, records) and differs from OCR by the learned value alone. Its bound comes
from an estimator-like source: ``LatticeEstimator`` rounds OCR's ``DisturbanceEstimator`` up to a
3 x 3 lattice over the trained range (``oracle``), ``FixedBound`` is one bound (``oracle_fixed``).

The grids: a solve takes seconds and every controller of a benchmark
scene asks for the same grids, so ``OracleGrids`` solves each (obstacles, bound) once, keeps its
field in memory, and, given a folder, stores it there as ``<key>.npz``: the key is the SHA-256 of
the obstacles, the bound, the grid, the control box, the solver and the robot radius, so a file
is only ever read back for the problem it solves. Files are written atomically (parallel
benchmark workers may race to write one: both write the same grid); reads never unpickle and
verify the stored value's checksum and problem.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from data.environments import Environment
from data.fields import in_bounds, interpolate, value_and_gradient
from data.settings import GridSpec, SolverSpec
from data.store import CorruptFileError, read_arrays, value_checksum
from ocr_vn.runtime import BoundEstimate, DisturbanceEstimator
from ocr_vn.spec import ControlBox, DeploymentSpec
from ocr_vn.utils import atomic_write_bytes

FORMAT_VERSION = 1
# covers the benchmark's arena (start and goal at x = -5, 5 m): 0.2 m and 10 degree cells
ORACLE_GRID = GridSpec(lo=(-7.0, -7.0, -math.pi), hi=(7.0, 7.0, math.pi), shape=(71, 71, 36))
_KEYS = ("format", "obstacles", "bound", "problem", "value", "value_sha256")


@functools.lru_cache(maxsize=2)
def _solver(grid: GridSpec, controls: ControlBox, solver: SolverSpec, robot_radius: float):
    """One compiled ``BRTSolver`` per process and problem shape (the bound is a traced argument)."""
    from data.solve import BRTSolver  # JAX only here, for the reference filter

    return BRTSolver(grid, controls, solver, robot_radius)


def lattice(lo: np.ndarray, hi: np.ndarray, points: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The per-axis lattice values over the trained range: two (points,) arrays (m/s, rad/s)."""
    return np.linspace(lo[0], hi[0], points), np.linspace(lo[1], hi[1], points)


def lattice_bound(estimate: np.ndarray, axes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(2,) the lattice point at or above ``estimate`` (2,) on each axis (the top one beyond it).

    An estimate above the lattice's top (outside the trained range) gets the top: the estimator
    clips it there for OCR as well, and the record says so.
    """
    chosen = []
    for value, axis in zip(np.asarray(estimate, dtype=float), axes, strict=True):
        index = min(int(np.searchsorted(axis, value, side="left")), len(axis) - 1)
        chosen.append(axis[index])
    return np.array(chosen)


class OracleGrids:
    """Exact value-and-gradient fields of scenes, solved once per problem.

    Args:
        folder: where solved grids are kept across processes and runs (None: memory only).
        grid: the state grid (``ORACLE_GRID``).
        solver: the solver's settings (None: ``SolverSpec()``).

    Attributes:
        solves: how many grids this object solved (the rest came from memory or ``folder``).
        loads: how many it read from ``folder``.
    """

    def __init__(
        self, folder: Path | str | None = None, grid: GridSpec = ORACLE_GRID, solver: SolverSpec | None = None
    ):
        self.folder = None if folder is None else Path(folder)
        self.grid = grid
        self.solver = SolverSpec() if solver is None else solver
        self.solves, self.loads = 0, 0
        self._fields: dict[str, np.ndarray] = {}

    def problem(self, controls: ControlBox, robot_radius: float) -> dict:
        """Everything but the obstacles and the bound that a value grid depends on (JSON-ready)."""
        return json.loads(
            json.dumps(
                {
                    "grid": asdict(self.grid),
                    "controls": asdict(controls),
                    "solver": asdict(self.solver),
                    "robot_radius": float(robot_radius),
                }
            )
        )

    def key(self, obstacles: np.ndarray, bound: np.ndarray, controls: ControlBox, robot_radius: float) -> str:
        """SHA-256 (hex) of the obstacles (n, 3), the bound (2,) and ``problem()``."""
        digest = hashlib.sha256()
        digest.update(np.ascontiguousarray(obstacles, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(bound, dtype=np.float64).tobytes())
        digest.update(json.dumps(self.problem(controls, robot_radius), sort_keys=True).encode())
        return digest.hexdigest()

    def field(
        self, obstacles: np.ndarray, bound: np.ndarray, controls: ControlBox, robot_radius: float
    ) -> np.ndarray:
        """(Nx, Ny, Ntheta, 4) float32 V (m) and grad V (see ``data.fields``) of one problem.

        Args:
            obstacles: (n, 3) circles (cx, cy, r) m.
            bound: (2,) the disturbance bound (m/s, rad/s).
            controls: the control box.
            robot_radius: m.
        """
        obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        bound = np.asarray(bound, dtype=np.float64)
        key = self.key(obstacles, bound, controls, robot_radius)
        if key not in self._fields:
            problem = self.problem(controls, robot_radius)
            path = None if self.folder is None else self.folder / f"{key}.npz"
            if path is not None and path.is_file():
                value = self._read(path, obstacles, bound, problem)
                self.loads += 1
            else:
                solver = _solver(self.grid, controls, self.solver, float(robot_radius))
                value = solver.solve(Environment(obstacles, bound)).value
                self.solves += 1
                if path is not None:
                    self._write(path, obstacles, bound, problem, value)
            self._fields[key] = value_and_gradient(value, self.grid)
        return self._fields[key]

    def _write(
        self, path: Path, obstacles: np.ndarray, bound: np.ndarray, problem: dict, value: np.ndarray
    ) -> None:
        arrays = {
            "format": np.array(FORMAT_VERSION),
            "obstacles": obstacles,
            "bound": bound,
            "problem": np.array(json.dumps(problem, sort_keys=True)),
            "value": np.ascontiguousarray(value, dtype=np.float32),
            "value_sha256": np.array(value_checksum(value)),
        }
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        atomic_write_bytes(path, buffer.getvalue())

    def _read(self, path: Path, obstacles: np.ndarray, bound: np.ndarray, problem: dict) -> np.ndarray:
        """The stored value grid, verified; CorruptFileError names the file and what failed."""
        arrays = read_arrays(path, _KEYS, "; delete it to re-solve")
        value = arrays["value"]
        problems = []
        if int(arrays["format"]) != FORMAT_VERSION:
            problems.append(f"format {int(arrays['format'])} != {FORMAT_VERSION}")
        if not np.array_equal(arrays["obstacles"], obstacles) or not np.array_equal(arrays["bound"], bound):
            problems.append("obstacles or bound differ from the key's")
        if json.loads(str(arrays["problem"])) != problem:
            problems.append("grid, controls, solver or radius differ from the key's")
        if value.dtype != np.float32 or value.shape != self.grid.shape:
            problems.append(f"value is {value.dtype}{value.shape}, expected float32{self.grid.shape}")
        elif value_checksum(value) != str(arrays["value_sha256"]):
            problems.append("value checksum mismatch")
        if problems:
            raise CorruptFileError(f"{path}: {'; '.join(problems)}; delete it to re-solve")
        return value


class LatticeEstimator:
    """OCR's ``DisturbanceEstimator``, its bound rounded up to the lattice (``lattice_bound``).

    Args:
        estimator: fed the pose estimate and the applied twist, as OCR's is.
        points: lattice points per axis over the estimator's trained range (3).
    """

    def __init__(self, estimator: DisturbanceEstimator, points: int = 3):
        self.estimator = estimator
        self.axes = lattice(estimator.bound_lo, estimator.bound_hi, points)

    def update(self, state: np.ndarray, applied_twist: np.ndarray | None) -> BoundEstimate:
        """``DisturbanceEstimator.update`` with ``bound`` on the lattice (``raw`` and ``clipped`` kept)."""
        estimate = self.estimator.update(state, applied_twist)
        return BoundEstimate(
            lattice_bound(estimate.bound, self.axes), estimate.raw, estimate.clipped, estimate.ready
        )


class FixedBound:
    """An estimator-like source of one fixed bound (2,) (m/s, rad/s)."""

    def __init__(self, bound: np.ndarray):
        self.bound = np.asarray(bound, dtype=float)

    def update(self, state: np.ndarray, applied_twist: np.ndarray | None) -> BoundEstimate:
        return BoundEstimate(self.bound.copy(), self.bound.copy(), False, True)


class ExactValue:
    """V and dV/dx_r of the true scene, in place of ``ValueFunction`` for ``SafetyFilter``.

    Before each filter call, ``locate(true_pose, relative_state)`` says where the robot truly is;
    the call then returns the exact V there (for the bound it is given) and its gradient rotated
    into the frame of ``relative_state`` (the one the filter's QP works in). Outside the grid, V
    is +inf (the filter passes the nominal twist).

    Args:
        obstacles: (n, 3) the scene's true circles (cx, cy, r) m.
        spec: the contract the filter reads (LiDAR, control box, trained ranges, robot radius).
        grids: the exact grids (solved or loaded on the first use of each bound).
        margin: m, the level V is compared with (``delta``): a cushion for the grid's
            interpolation error.
    """

    def __init__(self, obstacles: np.ndarray, spec: DeploymentSpec, grids: OracleGrids, margin: float = 0.1):
        self.obstacles, self.spec, self.grids, self.delta = obstacles, spec, grids, float(margin)
        self._pose = np.zeros(3)

    def locate(self, true_pose: np.ndarray, relative_state: np.ndarray) -> None:
        """Sets the true pose (3,) for the next call, and the frame of ``relative_state`` (3,)."""
        self._pose = np.asarray(true_pose, dtype=float)
        self._frame_heading = float(self._pose[2] - relative_state[2])

    def __call__(
        self, relative_state: np.ndarray, bound: np.ndarray, scan: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """(V m, dV/dx_r (3,)) at the located true pose for ``bound`` (2,); ``scan`` is not read."""
        grid = self.grids.grid
        if not in_bounds(grid, self._pose[None])[0]:
            return float("inf"), np.zeros(3)
        field = self.grids.field(self.obstacles, bound, self.spec.control, self.spec.robot_radius)
        value, gx, gy, gtheta = (float(v) for v in interpolate(field, grid, self._pose[None])[0])
        c, s = math.cos(self._frame_heading), math.sin(self._frame_heading)
        # world xy = frame xy + R(frame heading) x_r xy, so dV/dx_r xy = R^T dV/dxy
        return value, np.array([c * gx + s * gy, -s * gx + c * gy, gtheta])
