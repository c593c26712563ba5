"""Latency of the LCM safety node: from a pose's arrival to the safe twist's publication.

One process, LCM's in-process provider (memq://), the node on the robot's wall clock, a robot link
publishing at the control rate (50 Hz): a 10 Hz scan with an obstacle ahead, the nominal twist and
the pose estimate every period. Timed from just before ROBOT_STATE is published to the moment
SAFE_COMMAND is decoded on the robot's side: pose encoding, dispatch, the node's step (fail-safes,
network at batch 1, estimator, QP), twist and status encoding and publication, twist decoding. It
bounds the node's own arrival-to-publication time from above; a network provider (udpm://) adds
its transport. Two cases: the filter passing the nominal (V_psi > delta), and the QP active at
every step (delta above any value: the worst case). Beside them, ``SafetyNode.step`` alone.

Usage: ``python bench/bench_node.py [--model artifacts/export/ocr_vn.onnx] [--repeats 2000]``
(the model comes from ``make train``; without it the benchmark exports a randomly initialised
network of the default size, ``conf/model/siren.yaml``'s 3 x 256: latency depends on the size,
not on the weights). ``--repeats`` control periods per case (40 s at 2000).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import lcm
import numpy as np
from bench_filter import DEFAULT_SIZE, random_model
from timing import latency, model_arguments, timed

from ocr_node.link import RobotLink, pose_message, scan_message, twist_message
from ocr_node.loop import NodeLoop, wall_clock
from ocr_node.node import CONTROL_RATE, SafetyNode
from ocr_vn.runtime import ValueFunction

PERIOD = 1 / CONTROL_RATE  # s
NOMINAL = np.array([1.0, 0.0])
WARM_UP = 250  # control periods: the estimator's history (2 s + 2 s) fills first


def obstacle_scan(vf: ValueFunction) -> np.ndarray:
    scan = np.full(vf.spec.lidar.num_rays, vf.spec.lidar.max_range)
    scan[45:55] = 1.0  # an obstacle just ahead
    return scan


def round_trips(vf: ValueFunction, delta: float | None, periods: int) -> np.ndarray:
    """Seconds from publishing each pose to receiving its safe twist (periods,), paced at 50 Hz."""
    lc = lcm.LCM("memq://")
    NodeLoop(SafetyNode.from_model(vf, delta=delta), lc, clock=wall_clock)
    link = RobotLink(lc, vf.spec.lidar)
    scan, pose, seconds = obstacle_scan(vf), np.zeros(3), np.empty(periods)
    tick, origin = time.perf_counter(), wall_clock()
    for i in range(-WARM_UP, periods):
        tick += PERIOD
        time.sleep(max(0.0, tick - time.perf_counter()))
        stamp, sent = origin + round((i + WARM_UP + 1) * PERIOD * 1e6), wall_clock()  # the estimator's tick
        if i % 5 == 0:
            link.send_scan(stamp, scan)
        link.send_nominal(stamp, NOMINAL)
        start = time.perf_counter()
        link.send_pose(stamp, pose)
        twist, status = link.wait(sent)
        if i >= 0:
            seconds[i] = time.perf_counter() - start
        pose = pose + PERIOD * np.array([twist.v * np.cos(pose[2]), twist.v * np.sin(pose[2]), twist.w])
    assert status.faults == 0, status.reason
    return seconds


def step_alone(vf: ValueFunction, repeats: int) -> np.ndarray:
    """Seconds per ``SafetyNode.step`` with fresh inputs and the QP active (repeats,)."""
    node = SafetyNode.from_model(vf, delta=np.inf)
    scan, index = obstacle_scan(vf), iter(range(10**9))

    def one() -> None:
        i = next(index)
        now = round(i * PERIOD * 1e6)
        if i % 5 == 0:
            node.receive_scan(scan_message(now, scan, vf.spec.lidar))
        node.receive_nominal(twist_message(now, NOMINAL))
        node.receive_pose(pose_message(now, np.array([0.0, 0.0, 1e-3 * i])))
        node.step(now)

    return timed(one, repeats, warmup=WARM_UP)


def main() -> None:
    args = model_arguments(__doc__.splitlines()[0])
    with tempfile.TemporaryDirectory() as folder:
        path = args.model
        if not path.is_file():
            path, _ = random_model(*DEFAULT_SIZE, Path(folder))
            print(f"  (no {args.model}: a random {DEFAULT_SIZE[0]} x {DEFAULT_SIZE[1]} network)")
        vf = ValueFunction.load(path, threads=1)
        print(f"  node step alone, QP active                    : {latency(step_alone(vf, args.repeats))}")
        for name, delta in (("filter passing", -np.inf), ("QP active every step", np.inf)):
            seconds = round_trips(vf, delta, args.repeats)
            print(f"  ROBOT_STATE -> SAFE_COMMAND, {name:20s}: {latency(seconds)} ({len(seconds)} at 50 Hz)")


if __name__ == "__main__":
    main()
