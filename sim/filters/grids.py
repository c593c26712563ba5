"""The oracle's exact value grids: solved once per problem, kept in memory and on disk.

A solve takes seconds and every controller of a benchmark scene asks for the same grids, so
``OracleGrids`` solves each (obstacles, bound) once, keeps its field in memory, and, given a
folder, stores it there as ``<key>.npz``: the key is the SHA-256 of the obstacles, the bound, the
grid, the control box, the solver and the robot radius, so a file is only ever read back for the
problem it solves. Files are written atomically (parallel benchmark workers may race to write one:
both write the same grid); reads never unpickle and verify the stored value's checksum and problem.

The oracle solves with ``BRTSolver(fused=True)``: hj_reachability's scheme in whole-array
operations, several times faster than the store's bit-for-bit solve and within a few mm of it
(``tests/test_solve.py``). A grid the bit-for-bit solve wrote has another key and is not read.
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
from data.fields import value_and_gradient
from data.settings import GridSpec, SolverSpec
from data.store import CorruptFileError, read_arrays, value_checksum
from ocr_vn.spec import ControlBox
from ocr_vn.utils import atomic_write_bytes

FORMAT_VERSION = 1
# covers the benchmark's arena (start and goal at x = -5, 5 m): 0.2 m and 10 degree cells
ORACLE_GRID = GridSpec(lo=(-7.0, -7.0, -math.pi), hi=(7.0, 7.0, math.pi), shape=(71, 71, 36))
_KEYS = ("format", "obstacles", "bound", "problem", "value", "value_sha256")


@functools.lru_cache(maxsize=2)
def _solver(grid: GridSpec, controls: ControlBox, solver: SolverSpec, robot_radius: float, fused: bool):
    """One compiled ``BRTSolver`` per process and problem shape (the bound is a traced argument)."""
    from data.solve import BRTSolver  # JAX only here, for the reference filter

    return BRTSolver(grid, controls, solver, robot_radius, fused)


class OracleGrids:
    """Exact value-and-gradient fields of scenes, solved once per problem.

    Args:
        folder: where solved grids are kept across processes and runs (None: memory only).
        grid: the state grid (``ORACLE_GRID``).
        solver: the solver's settings (None: ``SolverSpec()``).
        fused: solve in whole-array operations (``BRTSolver``'s ``fused``); False solves as the
            grid store does, bit for bit ``hj.solve``.

    Attributes:
        solves: how many grids this object solved (the rest came from memory or ``folder``).
        loads: how many it read from ``folder``.
    """

    def __init__(
        self,
        folder: Path | str | None = None,
        grid: GridSpec = ORACLE_GRID,
        solver: SolverSpec | None = None,
        fused: bool = True,
    ):
        self.folder = None if folder is None else Path(folder)
        self.grid = grid
        self.solver = SolverSpec() if solver is None else solver
        self.fused = fused
        self.solves, self.loads = 0, 0
        self._fields: dict[str, np.ndarray] = {}
        self._keys: dict[tuple, str] = {}  # (obstacles, bound, controls, radius) -> key: a step asks again

    def problem(self, controls: ControlBox, robot_radius: float) -> dict:
        """Everything but the obstacles and the bound that a value grid depends on (JSON-ready)."""
        problem = {
            "grid": asdict(self.grid),
            "controls": asdict(controls),
            "solver": asdict(self.solver),
            "robot_radius": float(robot_radius),
        }
        if self.fused:  # absent for the bit-for-bit solve, so the grids stored before it keep their keys
            problem["fused"] = True
        return json.loads(json.dumps(problem))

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
        asked = (obstacles.tobytes(), bound.tobytes(), controls, float(robot_radius))
        key = self._keys.get(asked)
        if key is None:
            key = self._keys[asked] = self.key(obstacles, bound, controls, robot_radius)
        if key not in self._fields:
            problem = self.problem(controls, robot_radius)
            path = None if self.folder is None else self.folder / f"{key}.npz"
            if path is not None and path.is_file():
                value = self._read(path, obstacles, bound, problem)
                self.loads += 1
            else:
                solver = _solver(self.grid, controls, self.solver, float(robot_radius), self.fused)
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
