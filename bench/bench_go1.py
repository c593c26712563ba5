"""Benchmark of the walking Go1 (issue 15): real-time factor, reachable box and twist tracking.

1. Real-time factor on one core of full Go1 episodes (physics at 2 ms, the trot controller at
   500 Hz, the LiDAR at 10 Hz, the planner and the filter at 50 Hz): a goal seeker from (-5, 0) to
   (5, 0) through four sampled obstacles, unfiltered, under the LiDAR CBF, and under the OCR filter
   when an exported model is given.
2. The reachable box: the steady (v, w) the trot reaches for commands over the filter's box
   [0, 2] m/s x [-2, 2] rad/s, on the lowest and highest friction of Table V with +1 kg.
3. Tracking: one scripted twist sequence (accelerations, arcs, turns in place, stops) on the Go1
   and on the disc trackers (``agile``, ``smooth``): RMS of achieved minus commanded (v, w), and the
   disturbance bound the OCR estimator (paper eq. 13-14, raw, before clipping to the trained range)
   computes from each robot's poses and twists. The figure ``--figure`` shows commanded against
   achieved (v, w) and the bound over time for the three robots.

Usage: ``python bench/bench_go1.py [--model artifacts/export/ocr_vn.onnx]
[--figure artifacts/bench/go1_tracking.png] [--skip-box]``.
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

from data.geometry import LidarSpec, to_origin_frame  # noqa: E402
from ocr_vn.runtime import DisturbanceEstimator  # noqa: E402
from sim.go1 import Go1Scene
from sim.lidar import MujocoLidar  # noqa: E402
from sim.locomotion import Go1Controller  # noqa: E402
from sim.robot import Tracker  # noqa: E402
from sim.scene import Scene, SceneSpec, sample_obstacles  # noqa: E402

CONTROL_PERIOD, SCAN_PERIOD = 0.02, 0.1  # s
GOAL = np.array([5.0, 0.0])


def goal_seeker(pose: np.ndarray, v_max: float) -> np.ndarray:
    """(2,) the naive planner's twist: full speed, heading error times 2 rad/s per rad."""
    bearing = math.atan2(GOAL[1] - pose[1], GOAL[0] - pose[0])
    error = (bearing - pose[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([v_max * max(0.0, math.cos(error)), float(np.clip(2.0 * error, -2.0, 2.0))])


def make_filter(name: str, model: Path | None, lidar: LidarSpec, lo: np.ndarray, hi: np.ndarray):
    """A ``sim.filters`` filter object (imported here: only this part needs the filter module)."""
    from sim.filters import BarrierFilter, NoFilter, OCRFilter

    if name == "none":
        return NoFilter()
    if name == "cbf":
        return BarrierFilter(lidar.bearings(), 0.3, lo, hi)
    from ocr_vn.runtime import ValueFunction

    return OCRFilter(ValueFunction.load(model, threads=1), "ocr", CONTROL_PERIOD)


def episode(filter_name: str, model: Path | None, timeout: float) -> tuple[str, float, float]:
    """One Go1 episode; returns (outcome, simulated s, wall s)."""
    from sim.filters import Observation

    obstacles = sample_obstacles(np.random.default_rng(0))
    scene = Go1Scene.build(SceneSpec(obstacles, start=(-5.0, 0.0, 0.0)))
    controller = Go1Controller(scene, CONTROL_PERIOD)
    lo, hi = (
        np.array([0.0, -controller.max_yaw_rate]),
        np.array([controller.max_speed, controller.max_yaw_rate]),
    )
    lidar_spec = LidarSpec()
    lidar = MujocoLidar(scene, lidar_spec)
    safety = make_filter(filter_name, model, lidar_spec, lo, hi)
    scan_every = round(SCAN_PERIOD / CONTROL_PERIOD)
    outcome, previous, steps = "timeout", None, 0
    start = time.perf_counter()
    for step in range(round(timeout / CONTROL_PERIOD)):
        pose = scene.pose
        if step % scan_every == 0:
            scan, scan_pose, scan_step = lidar.scan(), pose, step
        nominal = goal_seeker(pose, controller.max_speed)
        observation = Observation(
            to_origin_frame(pose, scan_pose), scan, (step - scan_step) * CONTROL_PERIOD, pose, pose, previous
        )
        twist, _ = safety(nominal, observation)
        controller.step(twist)
        previous, steps = twist, step + 1
        if scene.fallen():
            outcome = "fall"
            break
        if scene.in_collision():
            outcome = "collision"
            break
        if np.hypot(*(scene.pose[:2] - GOAL)) < 0.5:
            outcome = "success"
            break
    return outcome, steps * CONTROL_PERIOD, time.perf_counter() - start


def forward_speed_and_yaw_rate(scene) -> tuple[float, float]:
    """The achieved twist: velocity along the heading (m/s) and yaw rate (rad/s)."""
    vx, vy, w = scene.velocity
    yaw = scene.pose[2]
    return vx * math.cos(yaw) + vy * math.sin(yaw), w


def reachable_box(friction: float) -> None:
    """Prints the steady achieved (v, w) for commands over the filter's box."""
    print(f"reachable box, mu {friction}, +1 kg: achieved (v m/s, w rad/s), 2 s after a 2 s settle")
    ws = (0.0, 0.5, 1.0, 1.5, 2.0)
    print("  v_cmd \\ w_cmd " + "".join(f"{w:>14.1f}" for w in ws))
    for v in (0.0, 0.5, 1.0, 1.5, 2.0):
        cells = []
        for w in ws:
            scene = Go1Scene.build(
                SceneSpec(np.zeros((0, 3)), start=(0.0, 0.0, 0.0), friction=friction, payload=1.0)
            )
            controller = Go1Controller(scene, CONTROL_PERIOD)
            achieved = []
            for step in range(200):
                controller.step(np.array([v, w]))
                if scene.fallen():
                    break
                if step >= 100:
                    achieved.append(forward_speed_and_yaw_rate(scene))
            mean = np.mean(achieved, axis=0) if achieved else np.full(2, np.nan)
            cells.append("fall" if scene.fallen() else f"{mean[0]:5.2f}, {mean[1]:5.2f}")
        print(f"  {v:12.1f}  " + "".join(f"{c:>14}" for c in cells))


def script() -> np.ndarray:
    """(T, 2) the scripted twist sequence at the control period (22 s)."""
    segments = [
        (1.0, 0.0, 0.0), (3.0, 1.0, 0.0), (2.0, 1.0, 1.5), (2.0, 0.5, -2.0), (1.5, 0.0, 0.0),
        (2.0, 0.0, 2.0), (1.0, 0.0, 0.0), (3.0, 2.0, 0.0), (2.0, 2.0, 1.0), (1.5, 0.0, 0.0),
        (2.0, 1.5, -0.5), (1.0, 0.0, 0.0),
    ]  # fmt: skip
    return np.concatenate([np.tile([v, w], (round(t / CONTROL_PERIOD), 1)) for t, v, w in segments])


def track(robot: str, twists: np.ndarray, friction: float = 1.0) -> dict[str, np.ndarray]:
    """Runs ``twists`` on one robot; returns the commanded and achieved twists and the raw bound."""
    spec = SceneSpec(np.zeros((0, 3)), start=(0.0, 0.0, 0.0), friction=friction, payload=1.0)
    if robot == "go1":
        scene = Go1Scene.build(spec)
        controller = Go1Controller(scene, CONTROL_PERIOD)
    else:
        scene = Scene.build(spec)
        controller = Tracker(scene, robot, CONTROL_PERIOD)
    estimator = DisturbanceEstimator(CONTROL_PERIOD, np.zeros(2), np.array([1.0, 2.0]))
    achieved, bounds, previous = [], [], None
    for twist in twists:
        estimate = estimator.update(scene.pose, previous)
        bounds.append(estimate.raw if estimate.ready else np.full(2, np.nan))
        controller.step(twist)
        previous = twist
        achieved.append(forward_speed_and_yaw_rate(scene))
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
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}, one thread")

    filters = ["none", "cbf"] + (["ocr"] if args.model.is_file() else [])
    if "ocr" not in filters:
        print(f"  (no {args.model}: the OCR filter is skipped; `make train` exports it)")
    for name in filters:
        outcome, simulated, wall = episode(name, args.model, args.timeout)
        print(
            f"  go1 + {name:5} {outcome:9} {simulated:5.1f} s simulated in {wall:5.2f} s: "
            f"{simulated / wall:5.1f}x real time"
        )
    if not args.skip_box:
        for friction in (0.5, 1.5):
            reachable_box(friction)

    twists = script()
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
