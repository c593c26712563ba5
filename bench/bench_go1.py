"""Benchmark of the walking Go1: real-time factor, reachable box and twist tracking.

Everything runs through the harness's one step function, ``sim.episode.Episode.step``.

1. Real-time factor on one core of full Go1 episodes (physics at 2 ms, the trot controller at
   500 Hz, the LiDAR at 10 Hz, the planner and the filter at 50 Hz): NVE from (-5, 0) to (5, 0)
   through four sampled obstacles, unfiltered, under the LiDAR CBF, and under the OCR filter
   when an exported model is given.
2. The reachable box: the steady (v, w) the trot reaches for commands over the filter's box
   [0, 2] m/s x [-2, 2] rad/s, on the lowest and highest friction of Table V with +1 kg.
3. Tracking: one scripted twist sequence (accelerations, arcs, turns in place, stops) on the Go1
   and on the disc trackers (``agile``, ``smooth``): RMS of achieved minus commanded (v, w), and the
   disturbance bound the OCR estimator (paper eq. 13-14, raw, before clipping to the trained range)
   computes from each robot's poses and twists. The figure ``--figure`` shows commanded against
   achieved (v, w) and the bound over time for the three robots.

Usage: ``python bench/bench_go1.py [--model artifacts/export/ocr_vn.onnx]
[--figure artifacts/bench/go1_tracking.png] [--skip-box] [--script-scale 1.0]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the target says

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ocr_vn.runtime import DisturbanceEstimator, ValueFunction  # noqa: E402
from sim.arena import sample_obstacles  # noqa: E402
from sim.episode import Episode, run_episode  # noqa: E402
from sim.types import EpisodeSpec  # noqa: E402

CONTROL_PERIOD = 0.02  # s, the episodes' default
FAR_GOAL = (1e3, 0.0)  # m: the box and tracking runs never reach it


def episode(
    filter_name: str, model: ValueFunction | None, timeout: float, policy: str = "go1"
) -> tuple[str, float, float]:
    """One Go1 episode of ``policy``; returns (outcome, simulated s, wall s)."""
    spec = EpisodeSpec(
        sample_obstacles(np.random.default_rng(0)),
        planner="NVE",
        policy=policy,
        filter=filter_name,
        timeout=timeout,
    )
    start = time.perf_counter()
    result = run_episode(spec, model)
    return result.outcome, result.duration, time.perf_counter() - start


def achieved_twist(scene) -> tuple[float, float]:
    """The robot's twist now: velocity along the heading (m/s) and yaw rate (rad/s)."""
    vx, vy, w = scene.velocity
    yaw = scene.pose[2]
    return vx * math.cos(yaw) + vy * math.sin(yaw), w


def commanded(policy: str, friction: float, twists: np.ndarray) -> tuple[Episode, list[tuple[float, float]]]:
    """Steps an empty arena's episode with the given nominal twists (T, 2), unfiltered; returns the
    episode and the achieved (v m/s along the heading, yaw rate rad/s) after each step."""
    spec = EpisodeSpec(
        np.zeros((0, 3)), policy=policy, start=(0.0, 0.0, 0.0), goal=FAR_GOAL, friction=friction, payload=1.0
    )
    runner, achieved = Episode(spec), []
    for twist in twists:
        runner.step(twist)
        if runner.scene.fallen():
            break
        achieved.append(achieved_twist(runner.scene))
    return runner, achieved


def reachable_box(friction: float) -> None:
    """Prints the steady achieved (v, w) for commands over the filter's box."""
    print(f"reachable box, mu {friction}, +1 kg: achieved (v m/s, w rad/s), 2 s after a 2 s settle")
    ws = (0.0, 0.5, 1.0, 1.5, 2.0)
    print("  v_cmd \\ w_cmd " + "".join(f"{w:>14.1f}" for w in ws))
    for v in (0.0, 0.5, 1.0, 1.5, 2.0):
        cells = []
        for w in ws:
            runner, achieved = commanded("go1", friction, np.tile([v, w], (200, 1)))
            mean = np.mean(achieved[100:], axis=0) if len(achieved) > 100 else np.full(2, np.nan)
            cells.append("fall" if runner.scene.fallen() else f"{mean[0]:5.2f}, {mean[1]:5.2f}")
        print(f"  {v:12.1f}  " + "".join(f"{c:>14}" for c in cells))


def script(scale: float = 1.0) -> np.ndarray:
    """(T, 2) the scripted twist sequence at the control period (22 s times ``scale``)."""
    segments = [
        (1.0, 0.0, 0.0), (3.0, 1.0, 0.0), (2.0, 1.0, 1.5), (2.0, 0.5, -2.0), (1.5, 0.0, 0.0),
        (2.0, 0.0, 2.0), (1.0, 0.0, 0.0), (3.0, 2.0, 0.0), (2.0, 2.0, 1.0), (1.5, 0.0, 0.0),
        (2.0, 1.5, -0.5), (1.0, 0.0, 0.0),
    ]  # fmt: skip
    return np.concatenate(
        [np.tile([v, w], (max(1, round(scale * t / CONTROL_PERIOD)), 1)) for t, v, w in segments]
    )


def track(robot: str, twists: np.ndarray, friction: float = 1.0) -> dict[str, np.ndarray]:
    """Runs ``twists`` on one robot; returns the commanded and achieved twists and the raw bound."""
    spec = EpisodeSpec(
        np.zeros((0, 3)), policy=robot, start=(0.0, 0.0, 0.0), goal=FAR_GOAL, friction=friction, payload=1.0
    )
    runner = Episode(spec)
    estimator = DisturbanceEstimator(CONTROL_PERIOD, np.zeros(2), np.array([1.0, 2.0]))
    achieved, bounds, previous = [], [], None
    for twist in twists:
        step = runner.step(twist)
        estimate = estimator.update(step.pose, previous)  # the pose at the start of the step
        bounds.append(estimate.raw if estimate.ready else np.full(2, np.nan))
        previous = step.applied
        achieved.append(achieved_twist(runner.scene))
    return {"commanded": twists, "achieved": np.array(achieved), "bound": np.array(bounds)}


def plot(runs: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 8))
    axes = fig.subplots(3, len(runs), sharex=True, squeeze=False)
    for column, (robot, run) in enumerate(runs.items()):
        t = np.arange(len(run["commanded"])) * CONTROL_PERIOD
        for row, label in enumerate(("v (m/s)", "w (rad/s)")):
            ax = axes[row, column]
            ax.plot(t, run["commanded"][:, row], "k--", lw=1, label="commanded")
            ax.plot(t, run["achieved"][:, row], "C0", lw=1, label="achieved")
            ax.set_ylabel(label)
        ax = axes[2, column]
        ax.plot(t, run["bound"][:, 0], "C1", label="dbar_xy (m/s)")
        ax.plot(t, run["bound"][:, 1], "C2", label="dbar_theta (rad/s)")
        ax.set_xlabel("t (s)")
        axes[0, column].set_title(robot)
    axes[0, 0].legend(loc="upper right")
    axes[2, 0].legend(loc="upper right")
    axes[2, 0].set_ylabel("estimated bound (raw)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--timeout", type=float, default=20.0)
    parser.add_argument("--figure", type=Path, default=Path("artifacts/bench/go1_tracking.png"))
    parser.add_argument("--skip-box", action="store_true", help="skip the reachable-box sweep (about 1 min)")
    parser.add_argument(
        "--script-scale", type=float, default=1.0, help="scales the tracking script's segments"
    )
    parser.add_argument(
        "--policies",
        nargs="+",
        default=["go1"],
        help="legged policies timed side by side (go1_true_state: no estimate)",
    )
    parser.add_argument(
        "--repeats", type=int, default=1, help="alternated runs per episode; the median is printed"
    )
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, one thread")

    model = ValueFunction.load(args.model, threads=1, batch_invariant=True) if args.model.is_file() else None
    if model is None:
        print(f"  (no {args.model}: the OCR filter is skipped; `make train` exports it)")
    for name in ["none", "cbf"] + (["ocr"] if model is not None else []):
        runs: dict[str, list[tuple[str, float, float]]] = {policy: [] for policy in args.policies}
        for _ in range(args.repeats):  # alternated, so that a change of load hits every policy
            for policy in args.policies:
                runs[policy].append(episode(name, model, args.timeout, policy))
        for policy, results in runs.items():
            outcome, simulated = results[0][:2]
            wall = float(np.median([r[2] for r in results]))
            print(
                f"  {policy} + {name:5} {outcome:9} {simulated:5.1f} s simulated in {wall:5.2f} s "
                f"(median of {args.repeats}): {simulated / wall:5.1f}x real time"
            )
    if not args.skip_box:
        for friction in (0.5, 1.5):
            reachable_box(friction)

    twists = script(args.script_scale)
    runs = {robot: track(robot, twists, friction=0.5) for robot in ("go1", "agile", "smooth")}
    print("tracking of the scripted sequence (mu 0.5, +1 kg): RMS of achieved - commanded, raw bound")
    for robot, run in runs.items():
        error = run["achieved"] - run["commanded"]
        rms = np.sqrt(np.mean(error**2, axis=0))
        bound = run["bound"]
        print(
            f"  {robot:6} v {rms[0]:.3f} m/s, w {rms[1]:.3f} rad/s; bound median "
            f"({np.nanmedian(bound[:, 0]):.2f}, {np.nanmedian(bound[:, 1]):.2f}), max "
            f"({np.nanmax(bound[:, 0]):.2f}, {np.nanmax(bound[:, 1]):.2f})"
        )
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    plot(runs, args.figure)
    print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
