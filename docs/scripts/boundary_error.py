"""The network's near-boundary error on the train split against the calib split, and where it lies.

Does the network fit the points it was trained on better than new ones?

    python docs/scripts/boundary_error.py artifacts [POINTS]

Reads the checkpoint ``ARTIFACTS/model/best.ckpt`` and the train and calib splits of the grid
store under ``ARTIFACTS/grids``. Scores ``POINTS`` (default 100,000) independent points of each
split, drawn as the calibration draws them (``calibration.scoring``: one origin anywhere free, its
scan and one state within 0.1 m of it per point), and prints for each split the near-boundary mean
|V_psi - V| with its breakdown by dbar_xy and by the deficit l - V (``calibration.breakdown``; a
bin without points prints ``-``). Equal figures on both splits mean the error is not a
generalisation gap: more training environments alone would not lower it. Last, over the calib
points with dbar_xy above 0.05 m/s, how the grid's deficit compares with dbar_xy T, the most a
disturbance can push a robot coming to rest over the horizon T. Prints only; writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from calibration.breakdown import bin_label, boundary_breakdown
from calibration.scoring import independent_counts, score
from data.pairs import SamplingSpec
from data.store import GridStore
from ocr_vn.checkpoint import load_network


def cell(value: float | None, spec: str, width: int = 0) -> str:
    """``value`` formatted by ``spec``, or ``-`` for None (an empty bin), right-aligned to ``width``."""
    return format("-" if value is None else format(value, spec), f">{width}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("artifacts", type=Path, nargs="?", default=Path("artifacts"))
    parser.add_argument("points", type=int, nargs="?", default=100_000, help="points per split")
    args = parser.parse_args(argv)
    artifacts, points = args.artifacts, args.points
    trained = load_network(artifacts / "model" / "best.ckpt")
    sampling = SamplingSpec(rel_radius=0.1, lidar=trained.spec.lidar)
    stores = {split: GridStore.open(artifacts, split) for split in ("train", "calib")}
    scored = {
        split: score(trained.net, store, sampling, independent_counts(store, points, 7), 7, desc=split)
        for split, store in stores.items()
    }
    train, calib = (boundary_breakdown(scored[split]) for split in ("train", "calib"))
    print(f"near-boundary points: train {train['points']:,}, calib {calib['points']:,}")
    train_mae, calib_mae = cell(train["mae"], ".4f"), cell(calib["mae"], ".4f")
    print(f"near-boundary mean |V_psi - V|: train {train_mae} m, calib {calib_mae} m")
    for key, title in (("by_disturbance", "dbar_xy (m/s)"), ("by_deficit", "l - V (m)")):
        print(f"\n{title:<16} {'train MAE':>10} {'bias':>8} {'calib MAE':>10} {'bias':>8} {'points':>8}")
        for a, b in zip(train[key], calib[key], strict=True):
            cells = " ".join(
                f"{cell(row['mae'], '.4f', 10)} {cell(row['bias'], '+.4f', 8)}" for row in (a, b)
            )
            print(f"{bin_label(b):<16} {cells} {b['points']:>8,}")
    scores, horizon = scored["calib"], stores["calib"].spec.solver.horizon
    pushed = scores.disturbance_bound[:, 0] > 0.05
    if pushed.any():
        ratio = (scores.clearance - scores.true)[pushed] / (horizon * scores.disturbance_bound[pushed, 0])
        p50, p90, p99 = np.quantile(ratio, [0.5, 0.9, 0.99])
        print(
            f"\ncalib deficit / (dbar_xy T), T = {horizon:g} s, "
            f"{pushed.sum():,} points with dbar_xy > 0.05 m/s: "
            f"median {p50:.3f}, 90th {p90:.3f}, 99th {p99:.3f}; above 1 on {np.mean(ratio > 1):.2%}"
        )
    still = (scores.clearance - scores.true)[~pushed]
    if len(still):
        print(f"deficit at dbar_xy <= 0.05 m/s: 99th percentile {np.quantile(still, 0.99):.3f} m")


if __name__ == "__main__":
    main()
