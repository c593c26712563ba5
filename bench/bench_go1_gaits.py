"""Step responses of the Go1's low-level policies: the box each one tracks, and its lag.

Each registered legged policy (``go1``, ``go1_slow``) stands still on an empty floor, then is given
one step command held for ``--hold`` seconds: forward at the top of its box, a turn in place at the
top of its box, and the box's corner (both at once). Reported per policy and floor:

- achieved: the mean of the achieved (v along the heading m/s, yaw rate rad/s) over the hold's
  last second, and its wobble (standard deviation over that second, the gait's sway);
- rise: the step-response rise time (s) from the command to the first time the achieved value,
  averaged over one gait period (centred, so that the average adds no lag), reaches 90 % of the
  command; ``-`` when it never does;
- the policy's box (``PolicyKind.box``), which the planner and the filter are given.

The floors are the benchmark's extremes (``sim.benchmark.conditions.DIFFICULTIES``): the lowest
friction with the highest payload, and the highest friction with the lowest payload.

Usage: ``python bench/bench_go1_gaits.py [--policies go1 go1_slow] [--hold 3.0]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402

import numpy as np  # noqa: E402

from sim.benchmark.conditions import DIFFICULTIES  # noqa: E402
from sim.robots import policy_kind  # noqa: E402
from sim.types import EpisodeSpec  # noqa: E402

CONTROL_PERIOD = 0.02  # s
SETTLE = 0.5  # s standing before the step


def floors() -> list[tuple[float, float]]:
    """(friction, payload kg): the lowest friction with the highest payload, and the reverse."""
    friction = [x for d in DIFFICULTIES.values() for interval in d["friction"] for x in interval]
    payload = [x for d in DIFFICULTIES.values() for interval in d["payload"] for x in interval]
    return [(min(friction), max(payload)), (max(friction), min(payload))]


def step_response(
    policy: str, twist: tuple[float, float], friction: float, payload: float, hold: float
) -> tuple[np.ndarray, bool, float]:
    """Achieved (v m/s along the heading, yaw rate rad/s) after each control period, (T, 2), from
    the step of ``twist`` on; whether the robot fell; the gait's period (s)."""
    kind = policy_kind(policy)
    spec = EpisodeSpec(np.zeros((0, 3)), payload=payload, friction=friction, policy=policy, start=(0, 0, 0))
    scene = kind.build_scene(kind.arena(spec))
    controller = kind.make_controller(scene, CONTROL_PERIOD)
    for _ in range(round(SETTLE / CONTROL_PERIOD)):
        controller.step(np.zeros(2))
    achieved = []
    for _ in range(round(hold / CONTROL_PERIOD)):
        controller.step(np.asarray(twist, dtype=float))
        if scene.fallen():
            return np.array(achieved).reshape(-1, 2), True, controller.gait.period
        vx, vy, w = scene.velocity
        yaw = scene.pose[2]
        achieved.append((vx * math.cos(yaw) + vy * math.sin(yaw), w))
    return np.array(achieved), False, controller.gait.period


def rise_time(signal: np.ndarray, target: float, period: float) -> float:
    """s from the step to the first time ``signal`` (T,), averaged over ``period`` s (centred),
    reaches 90 % of ``target``; nan if it never does (or ``target`` is 0)."""
    if target == 0:
        return math.nan
    width = max(1, round(period / CONTROL_PERIOD))
    smooth = np.convolve(signal, np.ones(width) / width, mode="same")
    reached = np.flatnonzero(smooth / target >= 0.9)
    return float((reached[0] + 1) * CONTROL_PERIOD) if len(reached) else math.nan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", nargs="+", default=["go1", "go1_slow"])
    parser.add_argument("--hold", type=float, default=3.0, help="s each step command is held (>= 1.5)")
    args = parser.parse_args()
    if not args.hold >= 1.5:
        parser.error(f"--hold must be at least 1.5 s (the last second is averaged), got {args.hold}")
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, one thread")
    last = round(1.0 / CONTROL_PERIOD)
    print(
        "policy    box v / w            floor          step (v, w)      "
        "achieved v, w (wobble)          rise v, w (s)"
    )
    for policy in args.policies:
        kind = policy_kind(policy)
        if kind.box is None:
            raise ValueError(f"policy {policy!r} has no box of its own (a disc tracker?): pick a legged one")
        v_hi, w_hi = kind.box.v[1], kind.box.w[1]
        for friction, payload in floors():
            for twist in ((v_hi, 0.0), (0.0, w_hi), (v_hi, w_hi)):
                achieved, fell, period = step_response(policy, twist, friction, payload, args.hold)
                box = f"[{kind.box.v[0]:.1f}, {v_hi:.2f}] / +-{w_hi:.1f}"
                floor = f"mu {friction:.2f} {payload:+.1f} kg"
                head = f"{policy:9} {box:20} {floor:14} ({twist[0]:.2f}, {twist[1]:.2f})  "
                if fell:
                    print(head + f"fell after {len(achieved) * CONTROL_PERIOD:.2f} s")
                    continue
                mean, wobble = achieved[-last:].mean(axis=0), achieved[-last:].std(axis=0)
                rise = [rise_time(achieved[:, k], twist[k], period) for k in (0, 1)]
                cells = " ".join("-" if math.isnan(r) else f"{r:.2f}" for r in rise)
                print(
                    head + f"{mean[0]:5.2f} ({wobble[0]:.2f}), {mean[1]:5.2f} ({wobble[1]:.2f})"
                    f"          {cells}"
                )


if __name__ == "__main__":
    main()
