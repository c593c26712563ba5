"""The disc's goal-reaching task as a Gymnasium environment over the benchmark's MuJoCo episodes.

Each reset draws a scene from Table III's distribution (``sim.benchmark.conditions``: four circles,
a difficulty's payload and friction, the difficulty itself uniform) under ``scene_seed``, which
the training keeps apart from the benchmark's seed, and builds the same ``sim.episode.Episode``
the benchmark runs (the ``agile`` tracker, no filter). An action is a twist in [-1, 1]^2
(``features.twist_of_action``) held for ``hold`` control steps, the scan period by default, so
the policy decides on each new scan, as ``runtime.AgilePolicy`` does at deployment.

The reward of one decision: ``progress`` per m the goal came nearer, minus ``time`` per decision,
minus ``collision`` at a contact, plus ``success`` within the goal radius (both end the episode);
the timeout truncates it. ``info`` carries the decision's least clearance (m, the reach-avoid
network's margin) and the episode's outcome at its end.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from sim.abs_baseline.features import FEATURES, TwistEstimate, observation, twist_of_action
from sim.benchmark.conditions import DIFFICULTIES, trial_condition
from sim.episode import Episode, follow, scan_interval
from sim.types import Decision, EpisodeSpec


@dataclass(frozen=True)
class Reward:
    """The shaping of one decision (see the module): progress per m, time per decision, and the
    terminal collision penalty and success bonus."""

    progress: float = 1.0
    time: float = 0.01
    collision: float = 10.0
    success: float = 5.0


class AgileDiscEnv(gym.Env):
    """One disc in Table III's scenes (see the module).

    Args:
        scene_seed: the scenes' seed (``trial_condition``'s); scene i of this environment is trial
            ``first_trial + i * stride`` of a difficulty drawn by its own generator.
        first_trial, stride: which trials this environment draws (vectorised copies interleave).
        timeout: s per episode.
        reward: the shaping.
        hold: control steps per decision (None: the scan period's).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scene_seed: int = 1,
        first_trial: int = 0,
        stride: int = 1,
        timeout: float = 20.0,
        reward: Reward = Reward(),
        hold: int | None = None,
    ):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (FEATURES,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.scene_seed, self.trial, self.stride = scene_seed, first_trial, stride
        self.timeout, self.reward, self.hold = timeout, reward, hold
        self.difficulties = tuple(DIFFICULTIES)
        self._rng = np.random.default_rng([scene_seed, first_trial])

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """The next scene's first observation (FEATURES,) and its difficulty (``info``); the
        scenes come from the environment's own draws, not from ``seed``."""
        super().reset(seed=seed)
        difficulty = self.difficulties[int(self._rng.integers(len(self.difficulties)))]
        condition = trial_condition(self.scene_seed, difficulty, self.trial)
        spec = EpisodeSpec(
            **condition.episode_fields(), planner="NVE", policy="agile", filter="none",
            timeout=self.timeout, seed=self.trial,
        )  # fmt: skip
        self.trial += self.stride
        self.episode = Episode(spec)
        self._hold = scan_interval(spec) if self.hold is None else self.hold
        self._twist = TwistEstimate(spec.control_period)
        self._goal = np.asarray(spec.goal, dtype=float)
        self._observe(np.zeros(2))
        self._distance = self._goal_distance()
        return self._features(), {"difficulty": difficulty}

    def _observe(self, twist: np.ndarray) -> None:
        self._pending = self.episode.observe(twist)
        self._twist.update(self._pending[1].pose)

    def _features(self) -> np.ndarray:
        seen = self._pending[1]
        return observation(seen.pose, seen.scan, self._goal, self._twist.twist)

    def _goal_distance(self) -> float:
        return float(np.hypot(*(self._goal - self.episode.scene.pose[:2])))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One decision: ``action`` (2,) held for ``hold`` control steps; returns the observation,
        the reward, whether a collision or the goal ended the episode, whether the timeout cut it,
        and ``info`` (the least clearance in m, the twist, the outcome at the end)."""
        twist = twist_of_action(action)
        episode, outcome, positions = self.episode, None, []
        for k in range(self._hold):
            if k:
                self._observe(twist)
            nominal, seen = self._pending
            decision = Decision(twist, False)
            follow([episode], [decision])
            step = episode.conclude(twist, seen, decision)
            positions.append(step.position)
            if step.outcome is not None:
                outcome = step.outcome
                break
        clearance = float(episode.clearance(np.array(positions)).min())
        distance = self._goal_distance()
        reward = self.reward.progress * (self._distance - distance) - self.reward.time
        self._distance = distance
        if outcome == "collision":
            reward -= self.reward.collision
        elif outcome == "success":
            reward += self.reward.success
        truncated = outcome is None and episode.index >= episode.max_steps
        if outcome is None and truncated:
            outcome = "timeout"
        if outcome is None:
            self._observe(twist)
        info = {"clearance": clearance, "twist": twist}
        if outcome is not None:
            info["outcome"] = outcome
        terminal = outcome in ("collision", "success")
        return self._features(), float(reward), terminal, truncated, info
