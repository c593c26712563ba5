"""The README's Table III blocks from a benchmark folder's ``trials.csv``, as Markdown.

    python docs/table_iii.py artifacts/sim
    python docs/table_iii.py artifacts/sim_legged --per-planner     # the Go1's table

Three tables, each trial one sampling unit (one scene x controller x filter episode):
the goal seekers (every planner with a goal, every policy and difficulty) per filter; one
difficulty per controller; the operator (HMN) per filter. Rates carry 95 % Wilson intervals.
``--per-planner`` prints instead, for each low-level policy, one row per filter with each planner's
outcomes, falls included (the legged robot's tables: ``go1`` and ``go1_slow``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ocr_vn.utils import wilson_interval
from sim.benchmark.results import read_csv
from sim.planners import planner_kind


def rate(rows: list[dict], outcome: str) -> str:
    """``p [lo, hi]`` of ``outcome`` among ``rows``."""
    count = sum(r["outcome"] == outcome for r in rows)
    lo, hi = wilson_interval(count, len(rows))
    return f"{count / len(rows):.2f} [{lo:.2f}, {hi:.2f}]"


def shares(rows: list[dict], outcomes: tuple[str, ...]) -> str:
    """``a / b / ...``: the share of ``rows`` ending in each of ``outcomes``."""
    return " / ".join(f"{sum(r['outcome'] == o for r in rows) / len(rows):.2f}" for o in outcomes)


def mean(rows: list[dict], key: str) -> str:
    """The mean of the finite values of ``key``, ``-`` without any."""
    values = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    return f"{sum(values) / len(values):.3f}" if values else "-"


def per_planner(rows: list[dict], filters: list[str]) -> None:
    """One row per filter: each planner's success / collision / timeout / fall (a goal-less planner:
    collision / fall), the collision rate with its interval, over the rows' policies and difficulties."""
    planners = list(dict.fromkeys(r["planner"] for r in rows))
    print(
        "| filter | " + " | ".join(planners) + " | bound clipped |\n| --- |" + " --- |" * (len(planners) + 1)
    )
    for name in filters:
        cells = []
        for planner in planners:
            cell = [r for r in rows if r["filter"] == name and r["planner"] == planner]
            outcomes = (
                ("success", "collision", "timeout", "fall")
                if planner_kind(planner).has_goal
                else ("collision", "fall")
            )
            cells.append(f"{shares(cell, outcomes)} (collision {rate(cell, 'collision')}, n={len(cell)})")
        print(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {mean([r for r in rows if r['filter'] == name], 'clipped')} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--difficulty", default="hard", help="the per-controller table's difficulty")
    parser.add_argument("--per-planner", action="store_true", help="one row per filter, planners as columns")
    args = parser.parse_args()
    rows = read_csv([args.folder / "trials.csv"])
    filters = list(dict.fromkeys(r["filter"] for r in rows))
    if args.per_planner:
        for index, policy in enumerate(dict.fromkeys(r["policy"] for r in rows)):
            print(("\n" if index else "") + f"{policy}:\n")
            per_planner([r for r in rows if r["policy"] == policy], filters)
        return
    seekers = [r for r in rows if planner_kind(r["planner"]).has_goal]
    operators = [r for r in rows if not planner_kind(r["planner"]).has_goal]
    n = len([r for r in seekers if r["filter"] == filters[0]])
    print(f"Goal seekers ({n} trials per row):\n")
    print("| filter | success | collision | timeout | stall | bound clipped |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in filters:
        cell = [r for r in seekers if r["filter"] == name]
        outcomes = " | ".join(rate(cell, o) for o in ("success", "collision", "timeout"))
        print(f"| {name} | {outcomes} | {mean(cell, 'stall')} | {mean(cell, 'clipped')} |")
    controllers = list(dict.fromkeys(f"{r['planner']}/{r['policy']}" for r in seekers))
    hard = [r for r in seekers if r["difficulty"] == args.difficulty]
    n = len([r for r in hard if r["filter"] == filters[0]]) // max(1, len(controllers))
    title = f"{args.difficulty.capitalize()}, per controller ({n} trials each"
    print(f"\n{title}; success / collision / timeout):\n")
    print("| filter | " + " | ".join(controllers) + " |\n| --- |" + " --- |" * len(controllers))
    for name in filters:
        cells = []
        for controller in controllers:
            cell = [r for r in hard if r["filter"] == name and f"{r['planner']}/{r['policy']}" == controller]
            cells.append(shares(cell, ("success", "collision", "timeout")))
        print(f"| {name} | " + " | ".join(cells) + " |")
    if operators:
        n = len([r for r in operators if r["filter"] == filters[0]])
        print(f"\nHMN ({n} trials per row):\n")
        print("| filter | collision | first intervention (s) | mean \\|u - u_nom\\| when active |")
        print("| --- | --- | --- | --- |")
        for name in filters:
            cell = [r for r in operators if r["filter"] == name]
            first, deviation = mean(cell, "first_intervention"), mean(cell, "deviation")
            print(f"| {name} | {rate(cell, 'collision')} | {first} | {deviation} |")


if __name__ == "__main__":
    main()
