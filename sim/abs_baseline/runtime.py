"""The trained ABS baseline at deployment, on ONNX Runtime (numpy and onnxruntime only).

- ``AgilePolicy``: ABS-Agile as a nominal controller (``sim.planners``' ``ABS``): on each new scan
  it maps the observation (``features``) to a twist, held until the next scan, as in training.
- ``ReachAvoidFilter``: ABS's switch (``sim.filters``' ``abs``): on each new scan (the rate its
  value was trained at) it reads the reach-avoid value Q(o, u_nom) of the nominal twist; at or
  above ``threshold`` (m) it passes the nominal until the next scan, below it searches a recovery
  twist by up to ``steps`` normalised gradient-ascent steps on Q from the nominal (the gradient
  by central differences, one batched query a step), stopping at the first twist whose value
  reaches the threshold, else taking the best it saw, and holds it until the next scan.
  Starting from the nominal and stopping there keeps the recovery near it, as ABS's search
  trades the value against the deviation.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import onnxruntime as ort

from ocr_vn.spec import ControlBox
from sim.abs_baseline.features import TwistEstimate, action_of_twist, observation, twist_of_action
from sim.types import Decision, Observation

POLICY_FILE = "agile.onnx"
REACH_AVOID_FILE = "reach_avoid.onnx"
GRADIENT_STEP = 0.02  # the central differences' step, in action units ([-1, 1] per axis)


@functools.lru_cache(maxsize=8)
def session(path: str) -> ort.InferenceSession:
    """One single-threaded ONNX Runtime session per file, shared by the episodes of a process."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no ABS model at {path}: train one with python -m sim.abs_baseline")
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    return ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])


class AgilePolicy:
    """ABS-Agile (see the module) for one episode.

    Args:
        folder: the trained ABS folder (``POLICY_FILE``).
        goal: (2,) m.
        box: the twists the robot tracks: the policy's twist is clipped into it.
        control_period: s between calls.
        hold: calls per decision (the scan period over the control period).
    """

    def __init__(
        self, folder: str | Path, goal: np.ndarray, box: ControlBox, control_period: float, hold: int
    ):
        self.session = session(str(Path(folder) / POLICY_FILE))
        self.goal, self.box, self.hold = np.asarray(goal, dtype=float), box, hold
        self.twist_estimate = TwistEstimate(control_period)
        self._calls, self._twist = 0, np.zeros(2)

    def __call__(self, pose: np.ndarray, scan: np.ndarray, scan_pose: np.ndarray | None = None) -> np.ndarray:
        twist = self.twist_estimate.update(pose)
        if self._calls % self.hold == 0:
            features = observation(pose, scan, self.goal, twist)[None]
            (action,) = self.session.run(None, {"observation": features})[0]
            self._twist = np.clip(twist_of_action(action), self.box.lo, self.box.hi)
        self._calls += 1
        return self._twist.copy()


class ReachAvoidFilter:
    """ABS's reach-avoid switch and recovery search (see the module) for one episode.

    Args:
        folder: the trained ABS folder (``REACH_AVOID_FILE``).
        goal: (2,) m; box: the twists the robot tracks, which a recovery is clipped into;
            control_period: s between calls.
        threshold: m, the value below which it recovers.
        steps: the most gradient steps of one search; step_size: each step's length in action
            units (the box mapped to [-1, 1]^2).
    """

    delta = None

    def __init__(
        self,
        folder: str | Path,
        goal: np.ndarray,
        box: ControlBox,
        control_period: float,
        threshold: float,
        steps: int,
        step_size: float,
    ):
        self.session = session(str(Path(folder) / REACH_AVOID_FILE))
        self.goal, self.box = np.asarray(goal, dtype=float), box
        self.threshold, self.steps, self.step_size = threshold, steps, step_size
        self.twist_estimate = TwistEstimate(control_period)
        # the point and its four central-difference neighbours, one query a step
        self._offsets = GRADIENT_STEP * np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.float32)
        self._recovery: np.ndarray | None = None

    def value(self, features: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q (n,) m of one observation (FEATURES,) and actions (n, 2)."""
        batch = np.repeat(features[None], len(actions), axis=0)
        feed = {"observation": batch, "action": np.asarray(actions, dtype=np.float32)}
        return self.session.run(None, feed)[0]

    def __call__(self, nominal: np.ndarray, seen: Observation) -> Decision:
        twist = self.twist_estimate.update(seen.pose)
        if seen.scan_age == 0:  # between scans, the last scan's choice holds
            self._recovery = self.recover(nominal, observation(seen.pose, seen.scan, self.goal, twist))
        if self._recovery is None:
            return Decision(np.asarray(nominal, dtype=float), False)
        return Decision(self._recovery.copy(), True)

    def recover(self, nominal: np.ndarray, features: np.ndarray) -> np.ndarray | None:
        """The recovery twist (2,) for observation ``features`` (FEATURES,), or None where the
        nominal's value reaches the threshold."""
        action = np.clip(action_of_twist(nominal), -1.0, 1.0).astype(np.float32)
        if self.value(features, action[None])[0] >= self.threshold:
            return None
        best, best_value = action, -np.inf
        for _ in range(self.steps):
            values = self.value(features, action + self._offsets)
            if values[0] > best_value:
                best, best_value = action, values[0]
            if values[0] >= self.threshold:
                break
            gradient = np.array([values[1] - values[2], values[3] - values[4]]) / (2 * GRADIENT_STEP)
            norm = float(np.hypot(*gradient))
            if norm == 0.0:
                break
            action = np.clip(action + self.step_size * gradient / norm, -1.0, 1.0).astype(np.float32)
        else:
            final = self.value(features, action[None])[0]
            if final > best_value:
                best = action
        return np.clip(twist_of_action(best), self.box.lo, self.box.hi)

    @classmethod
    def decide_many(
        cls, filters: list[ReachAvoidFilter], nominals: list[np.ndarray], observations: list[Observation]
    ) -> list[Decision]:
        """One decision after another (each search is sequential)."""
        return [f(n, o) for f, n, o in zip(filters, nominals, observations, strict=True)]
