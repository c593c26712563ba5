"""The moving-obstacle family's part of the report (``sim.benchmark.conditions``, family ``moving``).

From a folder's trial rows (``sim.benchmark.results``) and its ``stopping.json``
(``sim.benchmark.stopping``, written by the runner): the goal seekers among people up to a speed,
collisions against the people's speed (table and figure), and the box drop's contact-free rate
against the gap the box left. Every rate's sampling unit is the episode (one scene run once by one
controller and filter), with its 95 % Wilson interval; a collision counts as the robot's when it
was moving (``collision_moving``: faster than the stall detector's 0.05 m/s at the contact).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ocr_vn.runtime import StallDetector
from ocr_vn.utils import atomic_write_text, wilson_interval
from sim.benchmark.stopping import stopping_distance
from sim.filters import FILTERS
from sim.planners import PLANNERS
from sim.robots import POLICIES

SPEED_LIMIT = 0.8  # m/s, the people's speeds the goal seekers' target covers
SPEED_EDGES = (0.3, 0.5, 0.65, 0.8, 1.0)  # m/s, the people's speed bins
GAP_EDGES = (0.1, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)  # m, the box's gap bins


def moved_into(row: dict[str, Any]) -> bool:
    """Whether a row's collision found the robot moving (a row without a contact speed counts)."""
    speed = row.get("contact_speed")
    return row["outcome"] == "collision" and not (speed is not None and speed < StallDetector().speed)


def _filters(rows: list[dict[str, Any]]) -> list[str]:
    """The filters of ``rows`` in the registry's order (``sim.filters.FILTERS``)."""
    present = {r["filter"] for r in rows}
    return [name for name in FILTERS if name in present]


def _rate(hits: int, n: int) -> str:
    if n == 0:
        return "-"
    lo, hi = wilson_interval(hits, n)
    return f"{hits / n:.2f} [{lo:.2f}, {hi:.2f}]"


def write_stopping(out: Path, policies: list[str]) -> dict[str, Any]:
    """``stopping.json``: each policy's stop from its top speed (``sim.benchmark.stopping``)."""
    stops = {p: {**asdict(s), "gap": s.gap} for p, s in ((p, stopping_distance(p)) for p in policies)}
    atomic_write_text(out / "stopping.json", json.dumps(stops, indent=2))
    return stops


def people_table(rows: list[dict[str, Any]], limit: float = SPEED_LIMIT) -> list[str]:
    """Markdown: per controller and filter, the people scenes whose speed is at most ``limit``."""
    chosen = [r for r in rows if r["difficulty"] == "people" and r["obstacle_speed"] <= limit]
    cells: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    order = {name: i for i, name in enumerate([*PLANNERS, *POLICIES, *FILTERS])}
    for r in sorted(chosen, key=lambda r: (order[r["planner"]], order[r["policy"]], order[r["filter"]])):
        cells.setdefault((r["planner"], r["policy"], r["filter"]), []).append(r)
    lines = [
        "| controller | filter | n | success | collision | collision while moving | timeout "
        "| bound clipped |",
        "| --- " * 8 + "|",
    ]
    for (planner, policy, name), members in cells.items():
        n, count = len(members), lambda outcome: sum(m["outcome"] == outcome for m in members)  # noqa: B023
        clipped = [
            m["clipped"] for m in members if m.get("clipped") is not None and np.isfinite(m["clipped"])
        ]
        lines.append(
            f"| {planner}/{policy} | {name} | {n} | {_rate(count('success'), n)} | "
            f"{_rate(count('collision'), n)} | {_rate(sum(moved_into(m) for m in members), n)} | "
            f"{_rate(count('timeout'), n)} | "
            f"{f'{np.mean(clipped):.2f}' if clipped else '-'} |"
        )
    return lines


def summary_table(rows: list[dict[str, Any]], stops: dict[str, Any], limit: float = SPEED_LIMIT) -> list[str]:
    """Markdown, one row per filter, the goal seekers pooled: among people up to ``limit`` m/s
    (success, collision while moving) and the box drops that left each policy its stopping gap
    (contact-free)."""
    lines = [
        f"| filter | people up to {limit:g} m/s: n | success | collision while moving | box drops beyond "
        "the stopping gap: n | contact-free |",
        "| --- " * 6 + "|",
    ]
    for name in _filters(rows):
        people = [
            r
            for r in rows
            if r["filter"] == name and r["difficulty"] == "people" and r["obstacle_speed"] <= limit
        ]
        drops = [
            r
            for r in rows
            if r["filter"] == name and r["difficulty"] == "boxdrop" and r["policy"] in stops
            and r["drop_gap"] >= stops[r["policy"]]["gap"]
        ]  # fmt: skip
        successes = sum(r["outcome"] == "success" for r in people)
        lines.append(
            f"| {name} | {len(people)} | {_rate(successes, len(people))} | "
            f"{_rate(sum(moved_into(r) for r in people), len(people))} | {len(drops)} | "
            f"{_rate(sum(r['outcome'] != 'collision' for r in drops), len(drops))} |"
        )
    return lines


def _by_bins(
    rows: list[dict[str, Any]], key: str, edges: tuple[float, ...], hit
) -> dict[str, list[tuple[int, int]]]:
    """Per filter, (hits, n) in each bin of ``key`` (the last bin closed)."""
    found: dict[str, list[tuple[int, int]]] = {}
    for name in _filters(rows):
        counts = []
        for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            last = i == len(edges) - 2
            members = [
                r
                for r in rows
                if r["filter"] == name and lo <= r[key] and (r[key] <= hi if last else r[key] < hi)
            ]
            counts.append((sum(hit(m) for m in members), len(members)))
        found[name] = counts
    return found


def speed_table(rows: list[dict[str, Any]]) -> list[str]:
    """Markdown: collision while moving per filter and speed bin, pooled over the goal seekers."""
    people = [r for r in rows if r["difficulty"] == "people"]
    bins = _by_bins(people, "obstacle_speed", SPEED_EDGES, moved_into)
    heads = [f"{lo:g}-{hi:g} m/s" for lo, hi in zip(SPEED_EDGES[:-1], SPEED_EDGES[1:], strict=True)]
    lines = ["| filter | " + " | ".join(heads) + " |", "| --- " * (len(heads) + 1) + "|"]
    for name, counts in bins.items():
        lines.append(f"| {name} | " + " | ".join(f"{_rate(h, n)} (n {n})" for h, n in counts) + " |")
    return lines


def plot_speed(rows: list[dict[str, Any]], path: Path) -> None:
    """Collision rate while moving against the people's speed, one line per filter, with Wilson
    whiskers, pooled over the goal seekers."""
    people = [r for r in rows if r["difficulty"] == "people"]
    bins = _by_bins(people, "obstacle_speed", SPEED_EDGES, moved_into)
    centres = (np.array(SPEED_EDGES[:-1]) + np.array(SPEED_EDGES[1:])) / 2
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.subplots()
    for j, (name, counts) in enumerate(bins.items()):
        keep = [i for i, (_, n) in enumerate(counts) if n]
        rate = np.array([counts[i][0] / counts[i][1] for i in keep])
        lo, hi = np.array([wilson_interval(*counts[i]) for i in keep]).T
        x = centres[keep] + (j - len(bins) / 2) * 0.006
        ax.errorbar(
            x,
            rate,
            yerr=[np.maximum(rate - lo, 0), np.maximum(hi - rate, 0)],
            marker="o",
            capsize=2,
            label=name,
        )
    ax.axvline(SPEED_LIMIT, color="k", lw=0.8, ls=":")
    ax.axhline(0.02, color="r", lw=0.8, ls=":")
    ax.set_xlabel("people's speed (m/s)")
    ax.set_ylabel("collision rate while moving (per episode)")
    ax.set_title("Among people: goal seekers pooled (whiskers: 95 % Wilson)", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)


def gap_table(rows: list[dict[str, Any]], stops: dict[str, Any]) -> list[str]:
    """Markdown per policy: the box drop's contact-free rate per filter and gap bin, and the
    policy's stopping gap."""
    lines = []
    for policy in dict.fromkeys(r["policy"] for r in rows if r["difficulty"] == "boxdrop"):
        chosen = [r for r in rows if r["difficulty"] == "boxdrop" and r["policy"] == policy]
        bins = _by_bins(chosen, "drop_gap", GAP_EDGES, lambda m: m["outcome"] != "collision")
        heads = [f"{lo:g}-{hi:g} m" for lo, hi in zip(GAP_EDGES[:-1], GAP_EDGES[1:], strict=True)]
        stop = stops.get(policy)
        said = (
            f": from {stop['speed']:.2f} m/s it brakes in {stop['braking']:.2f} m and travels "
            f"{stop['reaction']:.2f} m in the scan period before it can see the box, so a box "
            f"{stop['gap']:.2f} m ahead leaves it room to stop"
            if stop
            else ""
        )
        lines += [
            f"**{policy}**{said}. Contact-free rate (PS and NVE pooled) by the gap the box left:",
            "",
            "| filter | " + " | ".join(heads) + " |",
            "| --- " * (len(heads) + 1) + "|",
        ]
        for name, counts in bins.items():
            lines.append(f"| {name} | " + " | ".join(f"{_rate(h, n)} (n {n})" for h, n in counts) + " |")
        lines.append("")
    return lines


def report_lines(out: Path, rows: list[dict[str, Any]]) -> list[str]:
    """The report's sections for a folder of the moving family (its figure written under ``out``)."""
    lines = []
    if any(r["difficulty"] == "people" for r in rows):
        plot_speed(rows, out / "speed.png")
        lines += [
            f"## Among people, at speeds up to {SPEED_LIMIT:g} m/s",
            "",
            *people_table(rows),
            "",
            "## Collisions while moving against the people's speed",
            "",
            *speed_table(rows),
            "",
            "![speed](speed.png)",
            "",
        ]
    if any(r["difficulty"] == "boxdrop" for r in rows):
        path = out / "stopping.json"
        stops = json.loads(path.read_text()) if path.is_file() else {}
        lines += ["## The box drop", "", *gap_table(rows, stops)]
    return lines
