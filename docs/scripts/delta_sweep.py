"""The README's delta-sweep figure: OCR's outcome rates against the deployed delta, per disc policy.

    python docs/delta_sweep.py artifacts/sweeps/delta40 "default model" [FOLDER LABEL ...]

Each folder is a ``python -m sim.benchmark benchmark.deltas=[...]`` output. Three panels show the
goal seekers' (PS and NVE) success, collision and timeout rates, the fourth HMN's collision rate
(where the folder ran HMN), each per disc policy with its 95 % Wilson band (the sampling unit: one
episode, each on its own scene for a given planner and policy). The calibrated levels of each
model at eps = 0.01 (``calibration_levels.json``) are marked under the axis. A second folder is
drawn dashed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ocr_vn.utils import wilson_interval
from sim.benchmark.results import read_csv

PANELS = (("goal", "success"), ("goal", "collision"), ("goal", "timeout"), ("HMN", "collision"))
MARKED = {"paper": "o", "conditional": "s", "clipped": "^"}
COLORS = {"agile": "C0", "smooth": "C3"}


def rates(rows: list[dict], group: str, outcome: str) -> tuple[list[float], np.ndarray]:
    """The deltas and, per delta, (rate, Wilson low, Wilson high) (D, 3) of ``outcome`` in ``rows``
    of the goal seekers (``group`` "goal") or of HMN."""
    chosen = [r for r in rows if (r["planner"] == "HMN") == (group == "HMN")]
    deltas = sorted({r["delta"] for r in chosen})
    out = []
    for d in deltas:
        at = [r for r in chosen if r["delta"] == d]
        hits = sum(r["outcome"] == outcome for r in at)
        out.append((hits / len(at), *wilson_interval(hits, len(at))))
    return deltas, np.array(out).reshape(-1, 3)


def main(args: list[str]) -> None:
    if len(args) < 2 or len(args) % 2:
        raise SystemExit("usage: python docs/delta_sweep.py FOLDER LABEL [FOLDER LABEL ...]")
    fig = Figure(figsize=(15, 3.8), layout="constrained")
    axes = fig.subplots(1, 4, sharey=True)
    for style, folder, label in zip(("-", "--"), args[::2], args[1::2], strict=False):
        rows = [r for r in read_csv(sorted(Path(folder, "trials").glob("*.csv"))) if r["filter"] == "ocr"]
        levels = json.loads(Path(folder, "calibration_levels.json").read_text())["statistics"]
        for policy, color in COLORS.items():
            mine = [r for r in rows if r["policy"] == policy]
            for ax, (group, outcome) in zip(axes, PANELS, strict=True):
                deltas, values = rates(mine, group, outcome)
                if not deltas:
                    continue
                ax.plot(deltas, values[:, 0], style, marker=".", color=color, label=f"{label}, {policy}")
                ax.fill_between(deltas, values[:, 1], values[:, 2], color=color, alpha=0.12, lw=0)
        for ax in axes:
            for statistic, marker in MARKED.items():
                level = next((e["delta"] for e in levels.get(statistic, []) if e["eps"] == 0.01), None)
                if level is not None and level > 0:
                    ax.plot(
                        level,
                        -0.04,
                        marker,
                        color="k",
                        ms=6,
                        clip_on=False,
                        mfc="none" if style == "--" else "k",
                    )
    for ax, (group, outcome) in zip(axes, PANELS, strict=True):
        ax.set_title(f"{'PS + NVE' if group == 'goal' else 'HMN'}: {outcome} rate")
        ax.set_xlabel("deployed delta (m)")
        ax.set_ylim(-0.06, 1.02)
    axes[0].set_ylabel("rate over episodes (95 % Wilson band)")
    axes[0].legend(fontsize=8)
    axes[3].text(
        0.98, 0.95, "markers: calibrated delta at eps 0.01\no paper  s conditional  ^ clipped",
        transform=axes[3].transAxes, ha="right", va="top", fontsize=7,
    )  # fmt: skip
    fig.savefig(Path(__file__).with_name("delta_sweep.png"), dpi=110)


if __name__ == "__main__":
    main(sys.argv[1:])
