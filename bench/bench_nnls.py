"""Speed of the stance-force NNLS: scipy's Lawson-Hanson routine against ``sim.robots.go1.nnls``.

The problems are the Go1 trot controller's own (``Go1Controller.stance_problem`` after each
physics step): ``--stand`` seconds standing (four feet, 22 x 16) and ``--trot`` seconds of a
turning trot (two feet, 14 x 8).
Each repeat solves every recorded problem of a size once by each route, in turn:

- scipy: ``scipy.optimize._slsqplib.nnls`` called from Python (what the controller called before
  its kernels were compiled);
- numba, from Python: ``sim.robots.go1.nnls.nnls`` called from a Python loop;
- numba, in a jitted loop: the same function called from compiled code (as the controller's
  kernels call it).

Printed: microseconds per solve, the median over the repeats, and the iterations per solve.

Usage: ``python bench/bench_nnls.py [--stand 0.4] [--trot 1.0] [--repeats 20]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize._slsqplib import nnls as lawson_hanson  # noqa: E402

from sim.arena import SceneSpec  # noqa: E402
from sim.robots.go1 import model as go1  # noqa: E402
from sim.robots.go1 import trot  # noqa: E402
from sim.robots.go1.nnls import nnls  # noqa: E402

MAX_ITERATIONS = 200


def record_problems(stand: float, trot_seconds: float) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The controller's NNLS problems by column count: {n: (lhs (k, m, n), rhs (k, m))}, one per
    physics step (the controller stepped one physics step at a time)."""
    spec = SceneSpec(np.zeros((0, 3)), obstacle_height=go1.OBSTACLE_HEIGHT, start=(0.0, 0.0, 0.0))
    scene = go1.Go1Scene.build(spec)
    dt = float(scene.model.opt.timestep)
    controller, recorded = trot.Go1Controller(scene, dt), []
    for i in range(round((stand + trot_seconds) / dt)):
        controller.step(np.array([0.0, 0.0]) if i * dt < stand else np.array([0.8, 1.0]))
        recorded.append(controller.stance_problem)
    sizes = sorted({lhs.shape[1] for lhs, _ in recorded})
    return {
        n: (
            np.stack([lhs for lhs, _ in recorded if lhs.shape[1] == n]),
            np.stack([rhs for lhs, rhs in recorded if lhs.shape[1] == n]),
        )
        for n in sizes
    }


# not cached: numba's cache of a caller does not notice a change to nnls.py, and would keep the old code
@numba.njit
def solve_all(lhs: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> int:
    """Solves problem i of lhs (k, m, n), rhs (k, m) into out (k, n); the total iterations (-1 on a
    failure)."""
    total = 0
    for i in range(lhs.shape[0]):
        iterations = nnls(lhs[i], rhs[i], out[i], MAX_ITERATIONS)
        if iterations < 0:
            return -1
        total += iterations
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stand", type=float, default=0.4, help="s standing (22 x 16 problems)")
    parser.add_argument("--trot", type=float, default=1.0, help="s trotting (14 x 8 problems)")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, numba {numba.__version__}")
    start = time.perf_counter()
    tiny_lhs, tiny_rhs = np.eye(2), np.ones(2)
    nnls(tiny_lhs, tiny_rhs, np.empty(2), MAX_ITERATIONS)
    solve_all(tiny_lhs[None], tiny_rhs[None], np.empty((1, 2)))
    print(f"compiled (nnls: or loaded from numba's cache) in {time.perf_counter() - start:.2f} s")
    for n, (lhs, rhs) in record_problems(args.stand, args.trot).items():
        count, m = lhs.shape[:2]
        out = np.empty((count, n))
        single = np.empty(n)
        pairs = list(zip(lhs, rhs, strict=True))
        reference = np.stack([lawson_hanson(a, b, MAX_ITERATIONS)[0] for a, b in pairs])
        iterations = solve_all(lhs, rhs, out)
        error = np.abs(out - reference).max() / np.abs(reference).max()
        times = {"scipy": [], "numba, from Python": [], "numba, in a jitted loop": []}
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            for a, b in pairs:
                lawson_hanson(a, b, MAX_ITERATIONS)
            t1 = time.perf_counter()
            for a, b in pairs:
                nnls(a, b, single, MAX_ITERATIONS)
            t2 = time.perf_counter()
            solve_all(lhs, rhs, out)
            t3 = time.perf_counter()
            for name, seconds in zip(times, (t1 - t0, t2 - t1, t3 - t2), strict=True):
                times[name].append(seconds / count)
        print(
            f"{m} x {n}: {count} problems, "
            f"{iterations / count:.1f} iterations per solve, largest difference from scipy "
            f"{error:.1e} of the largest entry"
        )
        for name, seconds in times.items():
            print(f"  {name:24} {np.median(seconds) * 1e6:6.2f} us per solve")


if __name__ == "__main__":
    main()
