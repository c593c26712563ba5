"""Where the network over-estimates V by metres, is an obstacle falling between the LiDAR's rays?

    python docs/scripts/thin_obstacles.py artifacts [--points 100]

Reads the checkpoint ``ARTIFACTS/model/best.ckpt`` and the calib split of the grid store under
``ARTIFACTS/grids``. Scores ``--points`` independent calibration points (``calibration.scoring``)
in every calib environment and, for each, finds the obstacles within the scan's range that no ray
hits when alone in the scene (between two rays, not hidden behind another obstacle). Prints, for
over-estimates V_psi - V above 0.5, 1 and 2 m, how many points and environments there are and how
many of them have such an obstacle, and the nearest one among the unsafe points (V <= 0). Prints
only; writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from calibration.scoring import equal_counts, score
from data.geometry import render_scan
from data.pairs import SamplingSpec
from data.store import GridStore
from ocr_vn.checkpoint import load_network


def between_rays(origin: np.ndarray, obstacles: np.ndarray, lidar) -> np.ndarray:
    """(n,) the surface distance (m) of each obstacle in range that no ray hits alone, else inf."""
    distance = np.hypot(*(obstacles[:, :2] - origin[:2]).T) - obstacles[:, 2]
    missed = [
        d < lidar.max_range and bool(np.all(render_scan(origin, circle[None], lidar) >= lidar.max_range))
        for d, circle in zip(distance, obstacles, strict=True)
    ]
    return np.where(missed, distance, np.inf)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("artifacts", type=Path, nargs="?", default=Path("artifacts"))
    parser.add_argument("--points", type=int, default=100, help="points per calib environment")
    args = parser.parse_args(argv)
    artifacts = args.artifacts
    trained = load_network(artifacts / "model" / "best.ckpt")
    store = GridStore.open(artifacts, "calib")
    lidar = trained.spec.lidar
    sampling = SamplingSpec(rel_radius=0.1, lidar=lidar)
    points = score(trained.net, store, sampling, equal_counts(store, args.points), seed=11)
    obstacles = {index: store.load(index).obstacles for index in store.indices}
    nearest = np.full(len(points), np.inf)  # surface distance of the nearest obstacle between rays
    radius = np.full(len(points), np.nan)
    for i, (index, origin) in enumerate(zip(points.environment, points.origin, strict=True)):
        gaps = between_rays(origin, obstacles[int(index)], lidar)
        if np.isfinite(gaps).any():
            nearest[i], radius[i] = gaps.min(), obstacles[int(index)][np.argmin(gaps), 2]
    missed = np.isfinite(nearest)
    for threshold in (0.5, 1.0, 2.0):
        over = points.scores > threshold
        found = over & missed
        line = (
            f"V_psi - V > {threshold} m: {over.sum()} of {len(points)} points in "
            f"{len(np.unique(points.environment[over]))} environments; {found.sum()} of them have an "
            f"obstacle between the rays"
        )
        if found.any():
            line += (
                f" (radius median {np.median(radius[found]):.2f} m, surface distance median "
                f"{np.median(nearest[found]):.1f} m, nearest {nearest[found].min():.1f} m)"
            )
        print(line)
    unsafe = points.true <= 0
    line = f"unsafe points: {unsafe.sum()}"
    if unsafe.any():
        line += f"; {missed[unsafe].mean():.1%} have an obstacle between the rays"
    if (unsafe & missed).any():
        line += f", the nearest {nearest[unsafe].min():.2f} m away"
    print(line)


if __name__ == "__main__":
    main()
