"""The benchmark's report: Table III style tables per difficulty (as Table VI) and the figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from sim.episode import EpisodeSpec, run_episode


def _percent(entry: dict[str, Any], outcome: str) -> str:
    return f"{entry[outcome]:.2f} [{entry[f'{outcome}_lo']:.2f}, {entry[f'{outcome}_hi']:.2f}]"


def _number(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.2f}"


def tables(summary: list[dict[str, Any]], difficulties: list[str]) -> list[str]:
    """Markdown: per difficulty, one row per controller and filter (rates with 95 % Wilson intervals)."""
    lines = []
    for difficulty in difficulties:
        entries = [e for e in summary if e["difficulty"] == difficulty]
        if not entries:
            continue
        lines += [
            f"### {difficulty} (n = {entries[0]['trials']} trials per row)",
            "",
            "| controller | filter | success | collision | timeout | v_bar (m/s) | r_bar | q_bar (m) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for e in entries:
            lines.append(
                f"| {e['planner']}/{e['policy']} | {e['filter']} | {_percent(e, 'success')} | "
                f"{_percent(e, 'collision')} | {_percent(e, 'timeout')} | {_number(e['v_bar'])} | "
                f"{_number(e['r_bar'])} | {_number(e['q_bar'])} |"
            )
        lines.append("")
    return lines


def plot_rates(summary: list[dict[str, Any]], filters: list[str], path: Path) -> None:
    """Success and collision rate per cell: one panel per difficulty, bars per controller and filter."""
    difficulties = list(dict.fromkeys(e["difficulty"] for e in summary))
    controllers = list(dict.fromkeys(f"{e['planner']}/{e['policy']}" for e in summary))
    fig = Figure(figsize=(4 + 2.2 * len(controllers), 3.2 * len(difficulties)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(difficulties), 1, squeeze=False)[:, 0])
    width = 0.8 / len(filters)
    for ax, difficulty in zip(axes, difficulties, strict=True):
        for j, name in enumerate(filters):
            cells = {
                f"{e['planner']}/{e['policy']}": e
                for e in summary
                if e["difficulty"] == difficulty and e["filter"] == name
            }
            x = np.arange(len(controllers)) + j * width
            success = [cells[c]["success"] if c in cells else 0 for c in controllers]
            collision = [cells[c]["collision"] if c in cells else 0 for c in controllers]
            ax.bar(x, success, width, label=f"{name} success", color=f"C{j}")
            ax.bar(x, [-c for c in collision], width, color=f"C{j}", alpha=0.45)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(np.arange(len(controllers)) + 0.4 - width / 2, controllers)
        ax.set_ylim(-1.05, 1.05)
        ax.set_ylabel("success (up) / collision (down)")
        ax.set_title(difficulty)
    axes[0].legend(ncol=min(len(filters), 6), fontsize=7, loc="lower left")
    fig.savefig(path, dpi=110)


def plot_safety_grid(
    rows: list[dict[str, Any]], filters: list[str], controller: tuple[str, str], path: Path
) -> None:
    """Collision-free rate over payload x friction bins for one controller and each filter (Fig. 5 style)."""
    chosen = [r for r in rows if (r["planner"], r["policy"]) == controller]
    payload_edges, friction_edges = np.linspace(-1, 1, 4), np.linspace(0.5, 1.5, 4)
    fig = Figure(figsize=(3.4 * len(filters) + 1, 3.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(filters), squeeze=False)[0])
    for ax, name in zip(axes, filters, strict=True):
        rate = np.full((3, 3), np.nan)
        for i in range(3):
            for j in range(3):
                cell = [
                    r for r in chosen if r["filter"] == name
                    and payload_edges[i] <= r["payload"] <= payload_edges[i + 1]
                    and friction_edges[j] <= r["friction"] <= friction_edges[j + 1]
                ]  # fmt: skip
                if cell:
                    rate[i, j] = np.mean([r["outcome"] != "collision" for r in cell])
        image = ax.imshow(
            rate.T, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", extent=(-1, 1, 0.5, 1.5), aspect="auto"
        )
        ax.set_title(name)
        ax.set_xlabel("payload (kg)")
    axes[0].set_ylabel("friction")
    fig.colorbar(image, ax=list(axes), label="collision-free rate (blank: no trial)")
    fig.suptitle(f"{controller[0]}/{controller[1]}")
    fig.savefig(path, dpi=110)


def plot_trajectories(settings: dict[str, Any], condition, path: Path, value_function) -> None:
    """One scene, each controller with no filter and with OCR (Fig. 4 style)."""
    controllers = [(p, q) for p in settings["planners"] for q in settings["policies"]]
    shown = [f for f in ("none", "ocr") if f in settings["filters"]] or settings["filters"][:1]
    fig = Figure(figsize=(4.2 * len(shown), 2.6 * len(controllers)), layout="constrained")
    axes = fig.subplots(len(controllers), len(shown), squeeze=False)
    for row, (planner, policy) in enumerate(controllers):
        for col, name in enumerate(shown):
            spec = EpisodeSpec(
                condition.obstacles, payload=condition.payload, friction=condition.friction, planner=planner,
                policy=policy, filter=name, timeout=settings["timeout"], seed=0,
            )  # fmt: skip
            result = run_episode(spec, value_function)
            ax = axes[row, col]
            for cx, cy, r in condition.obstacles:
                ax.add_patch(Circle((cx, cy), r, color="0.4"))
            xy = result.poses[:, :2]
            for i in range(len(xy) - 1):
                ax.plot(xy[i : i + 2, 0], xy[i : i + 2, 1], color="r" if result.active[i] else "g", lw=1.5)
            ax.add_patch(Circle(spec.goal, spec.goal_radius, fill=False, color="b"))
            ax.set_xlim(-6, 6)
            ax.set_ylim(-3.5, 3.5)
            ax.set_aspect("equal")
            ax.set_title(f"{planner}/{policy} + {name}: {result.outcome}", fontsize=9)
    fig.savefig(path, dpi=110)


def write_report(
    settings: dict[str, Any], rows: list[dict[str, Any]], summary: list[dict[str, Any]], out: Path
) -> None:
    """``report.md`` with the tables and the figures, under ``out``."""
    from sim.benchmark import DIFFICULTIES, trial_condition

    present = [d for d in DIFFICULTIES if any(e["difficulty"] == d for e in summary)]

    value_function = None
    if any(f.startswith("ocr") for f in settings["filters"]):
        from ocr_vn.runtime import ValueFunction

        value_function = ValueFunction.load(settings["model"])
    plot_rates(summary, settings["filters"], out / "rates.png")
    controller = (settings["planners"][0], settings["policies"][0])
    plot_safety_grid(rows, settings["filters"], controller, out / "safety_grid.png")
    difficulty = present[-1]
    plot_trajectories(
        settings, trial_condition(settings["seed"], difficulty, 0), out / "trajectories.png", value_function
    )
    lines = [
        "# MuJoCo benchmark",
        "",
        f"Seed {settings['seed']}, {settings['trials']} scenes per difficulty, "
        f"timeout {settings['timeout']} s; "
        "every controller and filter runs on the same scenes. Rates with 95 % Wilson intervals; v_bar, r_bar "
        "and q_bar over successful trials.",
        "",
        *tables(summary, present),
        "## Success and collision rates",
        "",
        "![rates](rates.png)",
        "",
        f"## Collision-free rate over payload and friction ({controller[0]}/{controller[1]})",
        "",
        "![safety grid](safety_grid.png)",
        "",
        f"## Trajectories on {difficulty} scene 0 (green: nominal, red: filtered)",
        "",
        "![trajectories](trajectories.png)",
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
