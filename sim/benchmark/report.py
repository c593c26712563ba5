"""The benchmark's report, from what the benchmark wrote: tables per difficulty (as Table VI) and figures.

Reads ``settings.json``, ``trials.csv``, ``summary.csv``, ``calibration_levels.json`` and the saved
trajectories of a benchmark folder (``sim.benchmark.results``); runs no episode. Goal-seeking controllers
get the paper's Table III columns; HMN, which has no goal, gets its collision rate, the time to
the first intervention and the mean ||u - u_nom|| while the filter is active instead of success.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from ocr_vn.utils import atomic_write_text
from sim.benchmark.conditions import DIFFICULTIES, Condition, scene_family, trial_condition
from sim.benchmark.moving import report_lines
from sim.benchmark.results import SceneTrajectories, read_csv, read_trajectories
from sim.filters import filter_kind
from sim.planners import planner_kind

PATCH_COLOUR = (0.45, 0.7, 0.95)  # a floor patch of its own friction, as the scenes draw it


def _percent(entry: dict[str, Any], outcome: str) -> str:
    return f"{entry[outcome]:.2f} [{entry[f'{outcome}_lo']:.2f}, {entry[f'{outcome}_hi']:.2f}]"


def _number(value: float | None) -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.2f}"


def _series(entries: list[dict[str, Any]]) -> list[tuple[str, float | None]]:
    """The (filter, delta) pairs of ``entries``, in order of appearance."""
    return list(dict.fromkeys((e["filter"], e["delta"]) for e in entries))


def _label(name: str, delta: float | None) -> str:
    return name if delta is None else f"{name} (delta {delta:.2f})"


def _speed_limit(limit: dict[str, float] | None) -> str:
    if limit is None:
        return "none (the QP may use the whole box)"
    return f"at most {limit['share']:g} x the nominal's forward speed, never under {limit['floor']:g} m/s"


def _leads(settings: dict[str, Any]) -> str:
    """Which filters read ahead, and by how much per policy (from a folder's stored settings)."""
    profiles = settings.get("profiles") or {}
    each = ", ".join(f"{name} {entry['lead']:g} s" for name, entry in profiles.items())
    tuned = settings.get("filter_settings") or {}
    readers = (
        "OCR, its ablations, the oracles and the CBF"
        if tuned.get("cbf_lead")
        else ("OCR, its ablations and the oracles (not the CBF)")
    )
    return f"{readers} read ahead by the policy's lead ({each})" if each else ""


def tables(summary: list[dict[str, Any]], difficulties: list[str]) -> list[str]:
    """Markdown per difficulty: the goal-seeking controllers' table (rates with 95 % Wilson
    intervals, stalls, v_bar, r_bar, q_bar, the clipped-bound fraction, the faster-than-asked
    fraction), then HMN's."""
    falls = any(e["fall"] > 0 for e in summary)
    lines = []
    for difficulty in difficulties:
        entries = [e for e in summary if e["difficulty"] == difficulty]
        if not entries:
            continue
        goal = [e for e in entries if planner_kind(e["planner"]).has_goal]
        operator = [e for e in entries if not planner_kind(e["planner"]).has_goal]
        lines += [f"### {difficulty} (n = {entries[0]['trials']} trials per row)", ""]
        if goal:
            fall = " fall |" if falls else ""
            lines += [
                f"| controller | filter | delta (m) | success | collision | timeout |{fall} stall | "
                "v_bar (m/s) | r_bar | q_bar (m) | bound clipped | faster than asked | excess (m/s) |",
                "| --- " * (13 + falls) + "|",
            ]
            for e in goal:
                fall = f" {_percent(e, 'fall')} |" if falls else ""
                lines.append(
                    f"| {e['planner']}/{e['policy']} | {e['filter']} | {_number(e['delta'])} | "
                    f"{_percent(e, 'success')} | {_percent(e, 'collision')} | "
                    f"{_percent(e, 'timeout')} |{fall} "
                    f"{_number(e['stall'])} | {_number(e['v_bar'])} | {_number(e['r_bar'])} | "
                    f"{_number(e['q_bar'])} | {_number(e['clipped'])} | {_number(e.get('overspeed'))} | "
                    f"{_number(e.get('excess_speed'))} |"
                )
            lines.append("")
        if operator:
            lines += [
                "| operator | filter | delta (m) | collision | first intervention (s) | "
                "mean ‖u - u_nom‖ when active | r_bar | bound clipped | faster than asked | excess (m/s) |",
                "| --- " * 10 + "|",
            ]
            for e in operator:
                lines.append(
                    f"| {e['planner']}/{e['policy']} | {e['filter']} | {_number(e['delta'])} | "
                    f"{_percent(e, 'collision')} | {_number(e['first_intervention'])} | "
                    f"{_number(e['deviation'])} | {_number(e['r_bar'])} | {_number(e['clipped'])} | "
                    f"{_number(e.get('overspeed'))} | {_number(e.get('excess_speed'))} |"
                )
            lines.append("")
    return lines


def plot_rates(summary: list[dict[str, Any]], path: Path) -> Figure:
    """Success and collision rate per cell: one panel per difficulty (easy to hard), bars per
    controller and filter, each with its 95 % Wilson interval over the cell's trials; returns the figure.

    A trial is one scene run once by one controller and filter, so each bar's sampling unit is the
    scene. Success points up, collision (faded) down; the legend sits below the panels.
    """
    seen = list(dict.fromkeys(e["difficulty"] for e in summary))
    difficulties = [d for d in DIFFICULTIES if d in seen] + [d for d in seen if d not in DIFFICULTIES]
    controllers = list(dict.fromkeys(f"{e['planner']}/{e['policy']}" for e in summary))
    series = _series(summary)
    fig = Figure(figsize=(4 + 2.2 * len(controllers), 1.2 + 3.2 * len(difficulties)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(difficulties), 1, squeeze=False)[:, 0])
    width = 0.8 / len(series)
    for ax, difficulty in zip(axes, difficulties, strict=True):
        trials = set()
        for j, (name, delta) in enumerate(series):
            cells = {
                f"{e['planner']}/{e['policy']}": e
                for e in summary
                if e["difficulty"] == difficulty and (e["filter"], e["delta"]) == (name, delta)
            }
            x = np.arange(len(controllers)) + j * width
            success = [cells[c]["success"] if c in cells else 0 for c in controllers]
            collision = [cells[c]["collision"] if c in cells else 0 for c in controllers]
            ax.bar(x, success, width, label=_label(name, delta), color=f"C{j}")
            ax.bar(x, [-c for c in collision], width, color=f"C{j}", alpha=0.45)
            present = [k for k, c in enumerate(controllers) if c in cells]
            if not present:
                continue
            trials |= {int(cells[controllers[k]]["trials"]) for k in present}
            for outcome, sign in (("success", 1.0), ("collision", -1.0)):
                rate = np.array([cells[controllers[k]][outcome] for k in present], dtype=float)
                lo = np.array([cells[controllers[k]][f"{outcome}_lo"] for k in present], dtype=float)
                hi = np.array([cells[controllers[k]][f"{outcome}_hi"] for k in present], dtype=float)
                # drawn at sign * rate: collision's interval [lo, hi] lies below the axis, flipped;
                # clipped at 0 where rounding puts a bound a hair past the rate (hi of n of n)
                below, above = (rate - lo, hi - rate) if sign > 0 else (hi - rate, rate - lo)
                below, above = np.maximum(below, 0.0), np.maximum(above, 0.0)
                ax.errorbar(
                    x[present], sign * rate, yerr=[below, above], fmt="none", ecolor="k", elinewidth=0.8,
                    capsize=2,
                )  # fmt: skip
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(np.arange(len(controllers)) + 0.4 - width / 2, controllers)
        ax.set_ylim(-1.05, 1.05)
        ax.set_ylabel("success (up) / collision (down)")
        n = ", ".join(str(k) for k in sorted(trials))
        ax.set_title(f"{difficulty} (n = {n} trials per cell)" if trials else difficulty)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncol=min(len(series), 6), fontsize=7,
        title="filter (bars: rate over trials, whiskers: 95 % Wilson interval)", title_fontsize=7,
    )  # fmt: skip
    fig.savefig(path, dpi=110)
    return fig


def plot_safety_grid(rows: list[dict[str, Any]], controller: tuple[str, str], path: Path) -> None:
    """Collision-free rate over payload x friction bins for one controller and each filter (Fig. 5 style)."""
    chosen = [r for r in rows if (r["planner"], r["policy"]) == controller]
    series = _series(chosen)
    payload_edges, friction_edges = np.linspace(-1, 1, 4), np.linspace(0.5, 1.5, 4)
    fig = Figure(figsize=(3.4 * len(series) + 1, 3.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(series), squeeze=False)[0])
    for ax, (name, delta) in zip(axes, series, strict=True):
        rate = np.full((3, 3), np.nan)
        for i in range(3):
            for j in range(3):
                cell = [
                    r for r in chosen if (r["filter"], r["delta"]) == (name, delta)
                    and payload_edges[i] <= r["payload"] <= payload_edges[i + 1]
                    and friction_edges[j] <= r["friction"] <= friction_edges[j + 1]
                ]  # fmt: skip
                if cell:
                    rate[i, j] = np.mean([r["outcome"] != "collision" for r in cell])
        image = ax.imshow(
            rate.T, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", extent=(-1, 1, 0.5, 1.5), aspect="auto"
        )
        ax.set_title(_label(name, delta), fontsize=9)
        ax.set_xlabel("payload (kg)")
    axes[0].set_ylabel("friction")
    fig.colorbar(image, ax=list(axes), label="collision-free rate (blank: no trial)")
    fig.suptitle(f"{controller[0]}/{controller[1]}")
    fig.savefig(path, dpi=110)


def plot_trajectories(scene: SceneTrajectories, path: Path, condition: Condition | None = None) -> None:
    """One saved scene, each controller with no filter and with OCR (or the first filter) (Fig. 4
    style); the scene's ``condition`` adds its boxes and floor patches (light blue) and frames the
    panels on everything drawn."""
    boxes = np.array([] if condition is None else condition.boxes).reshape(-1, 4)
    patches = np.array([] if condition is None else condition.patches).reshape(-1, 5)
    corners = np.concatenate(
        [
            [[-6.0, -3.5], [6.0, 3.5]],
            *[
                np.concatenate([b[:, :2] - b[:, 2:4], b[:, :2] + b[:, 2:4]])
                for b in (boxes, patches)
                if len(b)
            ],
        ]
    )
    lo, hi = corners.min(axis=0) - 0.3, corners.max(axis=0) + 0.3
    episodes = {}
    for e in scene.episodes:  # the first of each (controller, filter): the calibrated delta of a sweep
        episodes.setdefault((e.planner, e.policy, e.filter), e)
    controllers = list(dict.fromkeys((p, q) for p, q, _ in episodes))
    names = list(dict.fromkeys(f for _, _, f in episodes))
    shown = [f for f in ("none", "ocr") if f in names] or names[:1]
    aspect = (hi[1] - lo[1]) / (hi[0] - lo[0])
    fig = Figure(figsize=(4.2 * len(shown), 0.4 + 3.8 * aspect * len(controllers)), layout="constrained")
    axes = fig.subplots(len(controllers), len(shown), squeeze=False)
    for row, (planner, policy) in enumerate(controllers):
        for col, name in enumerate(shown):
            ax = axes[row, col]
            for cx, cy, hx, hy, _ in patches:
                ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, color=PATCH_COLOUR, lw=0))
            for cx, cy, hx, hy in boxes:
                ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, color="0.3", lw=0))
            for cx, cy, r in scene.obstacles:
                ax.add_patch(Circle((cx, cy), r, color="0.4"))
            ax.add_patch(Circle(scene.goal, scene.goal_radius, fill=False, color="b"))
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal")
            episode = episodes.get((planner, policy, name))
            if episode is None:
                continue
            xy = episode.poses[:, :2]
            for i in range(len(xy) - 1):
                ax.plot(xy[i : i + 2, 0], xy[i : i + 2, 1], color="r" if episode.active[i] else "g", lw=1.5)
            ax.set_title(f"{planner}/{policy} + {name}: {episode.outcome}", fontsize=9)
    fig.savefig(path, dpi=110)


def plot_delta_sweep(rows: list[dict[str, Any]], levels: dict[str, Any] | None, path: Path) -> None:
    """Success, collision and timeout rate against delta, for each filter a sweep overrides, over the
    goal-seeking controllers and every difficulty; the model's calibrated levels marked."""
    swept = [r for r in rows if filter_kind(r["filter"]).takes_delta and planner_kind(r["planner"]).has_goal]
    fig = Figure(figsize=(12, 3.6), layout="constrained")
    axes = fig.subplots(1, 3)
    for j, name in enumerate(dict.fromkeys(r["filter"] for r in swept)):
        deltas = sorted({r["delta"] for r in swept if r["filter"] == name})
        for ax, outcome in zip(axes, ("success", "collision", "timeout"), strict=True):
            rates = [
                np.mean([r["outcome"] == outcome for r in swept if (r["filter"], r["delta"]) == (name, d)])
                for d in deltas
            ]
            ax.plot(deltas, rates, "o-", color=f"C{j}", label=name)
    statistics = {} if levels is None else levels.get("statistics", {})
    marks = [  # a level the calibration could not certify (too few points for its eps) is None
        (score, level["eps"], level["delta"])
        for score, found in statistics.items()
        for level in found
        if level["delta"] is not None
    ]
    for ax, outcome in zip(axes, ("success", "collision", "timeout"), strict=True):
        for k, (score, eps, delta) in enumerate(marks):
            ax.axvline(delta, color=f"C{k + 3}", ls=":", lw=1, label=f"{score}, eps {eps:g}")
        if levels is not None and levels.get("deployed") is not None:
            ax.axvline(levels["deployed"], color="k", lw=1.2, label="deployed")
        ax.set_xlabel("delta (m)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{outcome} rate")
    axes[0].legend(fontsize=7)
    fig.savefig(path, dpi=110)


def write_report(out: Path) -> None:
    """``report.md`` and its figures under ``out``, from the files the benchmark wrote there."""
    out = Path(out)
    settings = json.loads((out / "settings.json").read_text())
    rows = read_csv([out / "trials.csv"])
    summary = read_csv([out / "summary.csv"])
    levels_path = out / "calibration_levels.json"
    levels = json.loads(levels_path.read_text()) if levels_path.is_file() else None
    family = settings.get("family", "table_iii")
    present = [d for d in scene_family(family).variants if any(e["difficulty"] == d for e in summary)]
    plot_rates(summary, out / "rates.png")
    controller = (settings["planners"][0], settings["policies"][0])
    plot_safety_grid(rows, controller, out / "safety_grid.png")
    lines = [
        "# MuJoCo benchmark",
        "",
        f"Seed {settings['seed']}, {max(e['trials'] for e in summary)} scenes per difficulty, "
        f"timeout {settings['timeout']} s, filter objective `{settings['objective']}`; every controller "
        "and filter runs on the same scenes. Rates with 95 % Wilson intervals; v_bar, r_bar and q_bar "
        "(each trial's minimum clearance) over successful trials; stall: the fraction of time slower "
        "than 0.05 m/s while the nominal asks more than 0.5 m/s; bound clipped: the fraction of steps "
        "whose estimated disturbance bound was clipped to the trained range; faster than asked: the "
        "fraction of the active steps whose forward speed exceeds the nominal's; excess: the most it "
        "exceeded it in a trial, averaged over the trials. Speed limit: "
        f"{_speed_limit(settings.get('speed_limit'))}. Lead: {_leads(settings) or 'not recorded'}.",
        "",
        *tables(summary, present),
        *(report_lines(out, rows) if family == "moving" else []),
        "## Success and collision rates",
        "",
        "![rates](rates.png)",
        "",
        f"## Collision-free rate over payload and friction ({controller[0]}/{controller[1]})",
        "",
        "![safety grid](safety_grid.png)",
        "",
    ]
    if settings.get("deltas"):
        plot_delta_sweep(rows, levels, out / "delta_sweep.png")
        lines += ["## Outcomes against delta", "", "![delta sweep](delta_sweep.png)", ""]
    # Table III's report draws its hardest difficulty; another family's, each of its variants
    for variant in present[-1:] if family == "table_iii" else present:
        saved = out / "trajectories" / f"{variant}_0000.npz"
        if not saved.is_file():
            continue
        name = "trajectories.png" if family == "table_iii" else f"trajectories_{variant}.png"
        condition = trial_condition(settings["seed"], variant, 0, family)
        plot_trajectories(read_trajectories(saved), out / name, condition)
        lines += [
            f"## Trajectories on {variant} scene 0 (green: nominal, red: filtered)",
            "",
            f"![trajectories]({name})",
            "",
        ]
    atomic_write_text(out / "report.md", "\n".join(lines))
