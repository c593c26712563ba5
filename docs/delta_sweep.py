"""The README's delta-sweep figure: success, collision and timeout rate against delta for two models.

    python docs/delta_sweep.py artifacts/sweeps/old "previous default" artifacts/sweeps/new "new default"

Each folder is a ``python -m sim.benchmark benchmark.deltas=[...]`` output; the calibrated levels
of each model (``calibration_levels.json``) are marked on its curve's colour.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from matplotlib.figure import Figure

from sim.benchmark.results import read_csv

OUTCOMES = ("success", "collision", "timeout")
MARKED = {"paper": "o", "conditional": "s", "clipped": "^", "joint": "v"}


def main(args: list[str]) -> None:
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    for color, (folder, label) in zip(("C0", "C3"), zip(args[::2], args[1::2], strict=True), strict=False):
        rows = [r for r in read_csv(sorted(Path(folder, "trials").glob("*.csv"))) if r["filter"] == "ocr"]
        deltas = sorted({r["delta"] for r in rows})
        levels = json.loads(Path(folder, "calibration_levels.json").read_text())["statistics"]
        for ax, outcome in zip(axes, OUTCOMES, strict=True):
            rates = [
                sum(r["outcome"] == outcome for r in rows if r["delta"] == d)
                / sum(r["delta"] == d for r in rows)
                for d in deltas
            ]
            ax.plot(deltas, rates, "-", color=color, label=label)
            for score, marker in MARKED.items():
                level = next((e["delta"] for e in levels.get(score, []) if e["eps"] == 0.01), None)
                if level is not None and level > 0:
                    ax.plot(level, -0.04, marker, color=color, ms=6, clip_on=False)
    for ax, outcome in zip(axes, OUTCOMES, strict=True):
        ax.set_title(f"{outcome} rate")
        ax.set_xlabel("deployed delta (m)")
        ax.set_ylim(-0.06, 1.02)
    axes[0].set_ylabel("rate over PS and NVE trials")
    axes[0].legend(fontsize=8)
    axes[2].text(
        0.98, 0.95, "markers: calibrated delta at eps 0.01\no paper  s conditional  ^ clipped  v joint",
        transform=axes[2].transAxes, ha="right", va="top", fontsize=7,
    )  # fmt: skip
    fig.savefig(Path(__file__).with_name("delta_sweep.png"), dpi=110)


if __name__ == "__main__":
    main(sys.argv[1:])
