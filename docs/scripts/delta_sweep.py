"""OCR's outcome rates on the disc against the deployed delta, per disc policy, for one or two models.

    python docs/scripts/delta_sweep.py artifacts/sweeps/delta40 "default model" [FOLDER LABEL] \
        [--output docs/figures/delta_sweep.png]

Each FOLDER is the output of a sweep, ``python -m sim.benchmark benchmark.deltas=[...]``: the
script reads its OCR rows from ``trials/*.csv`` and the calibrated levels from
``calibration_levels.json``. Three panels show the goal seekers' (PS and NVE) success, collision
and timeout rates, the fourth HMN's collision rate (where the folder ran HMN), each per disc
policy with its 95 % Wilson band (the sampling unit: one episode, each on its own scene for a
given planner and policy). The calibrated levels of each model at eps = 0.01 are marked under the
axis. A second folder is drawn dashed. Writes the PNG to ``--output`` (default
``docs/figures/delta_sweep.png``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ocr_vn.utils import wilson_interval
from sim.benchmark.results import read_csv

PANELS = (("goal", "success"), ("goal", "collision"), ("goal", "timeout"), ("HMN", "collision"))
MARKED = {"paper": "o", "conditional": "s", "clipped": "^"}
COLORS = {"agile": "C0", "smooth": "C3"}
FIGURE = Path(__file__).resolve().parents[1] / "figures" / "delta_sweep.png"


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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "sweeps", nargs="+", metavar="FOLDER LABEL", help="one or two sweep folders, each with its label"
    )
    parser.add_argument("--output", type=Path, default=FIGURE, help="the PNG (default: %(default)s)")
    parsed = parser.parse_args(argv)
    args = parsed.sweeps
    if len(args) % 2 or len(args) > 4:
        parser.error(f"expected one or two FOLDER LABEL pairs, got {len(args)} arguments: {args}")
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
    fig.savefig(parsed.output, dpi=110)
    print(f"wrote {parsed.output}")


if __name__ == "__main__":
    main()
