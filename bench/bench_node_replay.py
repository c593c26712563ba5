"""Replay figures of the LCM safety node: a pedestrian steps into the robot's path.

Each trial is a MuJoCo episode on an open floor: NVE drives from (-5, 0) to the goal (5, 0), the
OCR filter runs in a node on memq:// (``ocr_node.link.in_process_filter``), and every message is
recorded as an LCM event log. At 1.5 s a pedestrian (a disc of 0.3 m radius) steps in D m ahead of
the robot, on its heading, and leaves 3 s later. It is drawn into the LiDAR scans with the exact
ray-circle renderer that made the training scans (``data.geometry.render_scan``), not into the
physics: touching it shows as a clearance below zero, not as a collision. Each log is then
replayed through a fresh node with LCM's file provider, checked to reproduce the live commands
bit for bit, and measured with ``ocr_node.replay.replay_figures`` (an obstacle is in view when a
reading within 90 degrees of the heading is under 3.5 m; a stop is v <= 0.05 m/s while the nominal
asks for more). The sampling unit of every figure is the trial.

Usage: ``python bench/bench_node_replay.py [--model artifacts/export/ocr_vn.onnx]``; the model
comes from ``make train`` (a random network's figures would mean nothing). ``--policies``,
``--conditions``, ``--distances`` and ``--timeout`` shrink the set of trials.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import platform
import tempfile
from dataclasses import replace
from pathlib import Path

import lcm
import numpy as np

from data.geometry import render_scan
from ocr_node.link import NodeFilter, in_process_filter
from ocr_node.node import SafetyNode
from ocr_node.replay import read_scans, replay_figures, replay_log
from ocr_vn.runtime import ValueFunction
from sim.episode import run_episode
from sim.filters import FILTERS, FilterKind
from sim.types import EpisodeSpec

APPEAR, STAY = 1.5, 3.0  # s
RADIUS = 0.3  # m, the pedestrian's
DISTANCES = (1.0, 1.5, 2.0, 3.0)  # m ahead of the robot's centre when it steps in
CONDITIONS = {"easy": (0.0, 1.0), "slippery": (1.0, 0.6)}  # payload kg, friction
NEAR = 3.5  # m
STOP_SPEED = 0.1  # m/s: the robot's body (a trotting Go1 sways) counts as halted under it
FAR_AWAY = np.array([[0.0, 30.0, 0.1]])  # an episode needs an obstacle: this one no scan reaches


class Pedestrian:
    """Draws the pedestrian into the scans that the wrapped ``NodeFilter`` sends to the node."""

    def __init__(self, inner: NodeFilter, distance: float, context):
        self.inner, self.distance, self.box = inner, distance, context.deployment.control
        self.lead = context.lead
        self.true_pose = context.true_pose  # the world's truth: where the pedestrian is drawn from
        self.lidar, self.period = context.deployment.lidar, context.spec.control_period
        self.delta = inner.delta
        self.circle: np.ndarray | None = None
        self._index, self._raw, self._drawn = 0, None, None

    def __call__(self, nominal: np.ndarray, observation):
        t = self._index * self.period
        self._index += 1
        true_pose = self.true_pose()
        if self.circle is None and t >= APPEAR:
            x, y, theta = true_pose
            self.circle = np.array(
                [[x + self.distance * math.cos(theta), y + self.distance * math.sin(theta), RADIUS]]
            )
        if observation.scan is not self._raw:  # a new scan, taken at the true pose of this step
            self._raw = self._drawn = observation.scan
            if self.circle is not None and t < APPEAR + STAY:
                drawn = render_scan(true_pose, self.circle, self.lidar)
                self._drawn = np.minimum(observation.scan, drawn)
        return self.inner(nominal, replace(observation, scan=self._drawn))

    @classmethod
    def decide_many(cls, filters: list[Pedestrian], nominals: list, observations: list) -> list[tuple]:
        """Each episode's own call (a pedestrian is drawn into one robot's scans)."""
        return [f(n, o) for f, n, o in zip(filters, nominals, observations, strict=True)]


def trial(
    vf: ValueFunction, policy: str, condition: str, distance: float, timeout: float, folder: Path
) -> dict:
    log = folder / f"{policy}_{condition}_{distance}.lcmlog"
    built: list[Pedestrian] = []

    def build(context) -> Pedestrian:
        spec = context.spec
        inner = in_process_filter(
            vf, spec.control_period, spec.objective, spec.delta, context.deployment.control, record=log,
            lead=context.lead,
        )  # fmt: skip
        built.append(Pedestrian(inner, distance, context))
        return built[-1]

    FILTERS["ocr_node"] = FilterKind(build, needs_model=True)
    payload, friction = CONDITIONS[condition]
    spec = EpisodeSpec(FAR_AWAY, payload, friction, "NVE", policy, "ocr_node", timeout=timeout)
    result = run_episode(spec, vf)
    (pedestrian,) = built
    pedestrian.inner.close()
    node = SafetyNode.from_model(vf, spec.control_period, box=pedestrian.box, lead=pedestrian.lead)
    outputs = replay_log(log, node)
    recorded = [e.data for e in lcm.EventLog(str(log)) if e.channel == "SAFE_COMMAND"]
    if [t.encode() for t in outputs.twists] != recorded:
        raise AssertionError(f"the replay of {log} did not reproduce the live commands")
    figures = replay_figures(read_scans(log), outputs, near=NEAR)
    steps = np.arange(len(result.poses)) * spec.control_period
    present = (steps >= APPEAR) & (steps < APPEAR + STAY)
    gaps = np.hypot(*(result.poses[present, :2] - pedestrian.circle[0, :2]).T) - RADIUS - spec.robot_radius
    # the robot's own stop (physics): its planar speed after a step under STOP_SPEED
    halted = np.flatnonzero(present & (result.speed <= STOP_SPEED))
    halt = halted[0] if halted.size else None
    first_step = int(np.argmax(present))
    path = np.hypot(*np.diff(result.poses[first_step : (halt or first_step) + 2, :2], axis=0).T).sum()
    return {
        "policy": policy, "condition": condition, "distance": distance, "outcome": result.outcome,
        "stop": figures.time_to_stop, "intervene": figures.time_to_intervene,
        "resume": figures.time_to_resume,
        "false": figures.false_stops, "fail_safe": figures.fail_safe_stops, "clearance": float(gaps.min()),
        "halt": [math.nan if halt is None else (halt + 1) * spec.control_period - APPEAR],
        "travelled": float(path) if halt is not None else math.nan,
    }  # fmt: skip


def first(values: list[float]) -> float:
    return values[0] if values else math.nan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    go1 = ["go1"] if importlib.util.find_spec("mujoco_playground") else []
    parser.add_argument("--policies", nargs="+", default=["agile", *go1])
    parser.add_argument("--conditions", nargs="+", choices=list(CONDITIONS), default=list(CONDITIONS))
    parser.add_argument("--distances", nargs="+", type=float, default=list(DISTANCES), help="m")
    parser.add_argument("--timeout", type=float, default=15.0, help="s per episode")
    args = parser.parse_args()
    if not args.model.is_file():
        raise SystemExit(f"no model at {args.model}: run `make train` first")
    vf = ValueFunction.load(args.model, threads=1)
    print(
        f"machine: {platform.machine()}, Python {platform.python_version()}, one thread; model {args.model}"
    )
    print(f"delta {vf.delta:.3f} m; pedestrian at {APPEAR} s for {STAY} s; in view under {NEAR} m")
    print(
        "  policy condition  D m   outcome  intervene  stop cmd  resume  robot halted  after m  false"
        "  clearance m  fail-safe"
    )
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for policy in args.policies:
            for condition in args.conditions:
                for distance in args.distances:
                    row = trial(vf, policy, condition, distance, args.timeout, Path(folder))
                    rows.append(row)
                    times = "".join(f"{first(row[name]):7.2f} s" for name in ("intervene", "stop", "resume"))
                    print(
                        f"  {policy:6s} {condition:9s} {distance:4.1f}  {row['outcome']:8s} {times}"
                        f"  {first(row['halt']):9.2f} s  {row['travelled']:6.2f}  {row['false']:4d}"
                        f"  {row['clearance']:10.2f}   {row['fail_safe'] or '-'}"
                    )
    for name in ("intervene", "stop", "resume", "halt"):
        values = np.array([first(r[name]) for r in rows])
        done = values[~np.isnan(values)]
        spread = f"median {np.median(done):.2f} s, max {done.max():.2f} s" if done.size else "none"
        print(f"  time to {name:9s}: {done.size} of {len(rows)} trials, {spread}")
    contacts = sum(r["clearance"] < 0 for r in rows)
    goals = sum(r["outcome"] == "success" for r in rows)
    false = sum(r["false"] for r in rows)
    print(f"  false stops {false}, contacts with the pedestrian (clearance < 0) {contacts}, goals {goals}")


if __name__ == "__main__":
    main()
