"""Benchmark of the scan-based obstacle speed estimator on the simulated LiDAR: its error and its cost.

``ScanMotionEstimator`` reads the scans of MuJoCo's ray casting (``sim.lidar.MujocoLidar``) inside
``sim.episode.Episode``, on the agile disc robot without a filter, fed at every control step with
the step's scan, the pose it was taken at and its time (a control step between two scans repeats
it). Three kinds of case:

- head-on: a person (radius 0.25 m) walks from 4 m straight at the robot, which stands or drives
  at 0.5 m/s towards them, until they are 1 m apart (centre to centre);
- crossing: a person walks across the robot's line of sight 2.5 m ahead, the robot standing;
- static: the circles of medium scenes 0-4, the robot driving 1.5 m/s from (-5, 0) with
  w = 0.5 sin(t) rad/s for 4 s (or to a contact), no movers: every speed read is false.

For the people: the median and 90th percentile over scans of the per-scan estimate
(``last_estimate``) while the person is 1-3 m away, the median's ratio to the true speed and the
share of scans that read 0. For the static drives (each one's first scan left out: it has none
before it): the median, 90th percentile and maximum, and the share reading 0. Then
the cost of ``update`` (median µs, ``time.perf_counter``) on a new scan and on a repeated one, over
the static drives.

Usage: ``python bench/bench_obstacle_motion.py [--speeds 0.3 0.6 0.9] [--scenes 5]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as a benchmark worker has

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ocr_vn.runtime.obstacle_motion import ScanMotionEstimator  # noqa: E402
from sim.benchmark.conditions import trial_condition  # noqa: E402
from sim.episode import Episode  # noqa: E402
from sim.movers import Mover  # noqa: E402
from sim.types import EpisodeSpec  # noqa: E402

NEAR, FAR = 1.0, 3.0  # m, centre to centre: the people's scans that count, and where a run stops
FAR_GOAL = (100.0, 0.0)  # m: never reached


def cpu_model() -> str:
    """The CPU's "model name" from /proc/cpuinfo ("unknown CPU" where there is none)."""
    path = Path("/proc/cpuinfo")
    lines = path.read_text().splitlines() if path.exists() else []
    return next(
        (line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), "unknown CPU"
    )


def drive(spec: EpisodeSpec, twist, duration: float, stop=None) -> tuple[list, list, list, str | None]:
    """Steps ``spec`` with the nominal ``twist(t)`` (2,) for ``duration`` s, to a contact or until
    ``stop(step)``; returns each new scan's (estimate m/s, the step), the µs of every ``update``
    on a new scan and on a repeated one, and the last step's outcome."""
    episode = Episode(spec)
    estimator = ScanMotionEstimator(episode.deployment.lidar)
    period = spec.control_period
    scans, new, repeated = [], [], []
    for k in range(int(round(duration / period))):
        step = episode.step(np.asarray(twist(k * period), dtype=float))
        scan_index = k - round(step.scan_age / period)  # integer: k * period - age drifts by an ulp
        start = time.perf_counter()
        estimator.update(step.scan, step.scan_pose, scan_index * period)
        spent = 1e6 * (time.perf_counter() - start)
        (new if scan_index == k else repeated).append(spent)
        if scan_index == k:
            scans.append((estimator.last_estimate, step))
        if step.outcome is not None or (stop is not None and stop(step)):
            break
    return scans, new, repeated, step.outcome


def person_case(waypoints, speed: float, v: float, duration: float) -> tuple[int, float, float, float]:
    """(scans counted, median m/s, 90th percentile m/s, share reading 0) for one person walking
    ``waypoints`` at ``speed`` while the robot drives at ``v`` m/s from the origin along +x."""
    person = Mover("person", 0.25, waypoints, speed=speed)
    spec = EpisodeSpec(np.zeros((0, 3)), policy="agile", filter="none", start=(0.0, 0.0, 0.0),
                       goal=FAR_GOAL, movers=(person,))  # fmt: skip

    def apart(step) -> float:
        return math.dist(step.pose[:2], step.movers[0, :2])

    scans, *_ = drive(spec, lambda t: (v, 0.0), duration, stop=lambda s: apart(s) < NEAR)
    read = np.array([e for e, step in scans if NEAR <= apart(step) <= FAR])
    return len(read), float(np.median(read)), float(np.percentile(read, 90)), float(np.mean(read == 0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speeds", nargs="+", type=float, default=[0.3, 0.6, 0.9], help="m/s")
    parser.add_argument("--scenes", type=int, default=5, help="medium scenes of the static drives")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"{cpu_model()}, one thread"
    )
    print(
        f"{'case':28} {'true':>5} {'scans':>5} {'median':>7} {'p90':>6} {'max':>6} {'ratio':>6} {'zero':>5}"
    )
    for v in (0.0, 0.5):
        for speed in args.speeds:
            row = person_case(((4.0, 0.0), (-4.0, 0.0)), speed, v, 3.0 / (speed + v) + 1.0)
            print(f"{f'head-on, robot {v} m/s':28} {speed:5.2f} {row[0]:5d} {row[1]:7.3f} {row[2]:6.3f} "
                  f"{'':>6} {row[1] / speed:6.2f} {row[3]:5.0%}")  # fmt: skip
    for speed in args.speeds:
        row = person_case(((2.5, -3.0), (2.5, 3.0)), speed, 0.0, 5.0 / speed)
        print(f"{'crossing 2.5 m ahead':28} {speed:5.2f} {row[0]:5d} {row[1]:7.3f} {row[2]:6.3f} "
              f"{'':>6} {row[1] / speed:6.2f} {row[3]:5.0%}")  # fmt: skip
    static, new, repeated, contacts = [], [], [], 0
    for i in range(args.scenes):
        spec = EpisodeSpec(trial_condition(0, "medium", i).obstacles, policy="agile", filter="none",
                           start=(-5.0, 0.0, 0.0), goal=FAR_GOAL)  # fmt: skip
        scans, n, r, outcome = drive(spec, lambda t: (1.5, 0.5 * math.sin(t)), 4.0)
        contacts += outcome == "collision"
        static += [e for e, _ in scans[1:]]  # the first scan has none before it: 0 by design
        new += n
        repeated += r
    read = np.array(static)
    print(f"{f'static, {args.scenes} medium scenes':28} {0.0:5.2f} {len(read):5d} {np.median(read):7.3f} "
          f"{np.percentile(read, 90):6.3f} {read.max():6.3f} {'':>6} {np.mean(read == 0):5.0%}")  # fmt: skip
    print(f"  (static drives ending in a contact: {contacts} of {args.scenes})")
    print(
        f"update cost: {np.median(new):.0f} µs on a new scan ({len(new)} calls), "
        f"{np.median(repeated):.1f} µs on a repeated one ({len(repeated)} calls)"
    )


if __name__ == "__main__":
    main()
