"""Online disturbance-bound estimation (paper eq. 13-14; SPEC section 9).

Every control period eta, the estimator rolls the disturbance-free model (Euler) forward from
the state k steps back with the twists applied since, and takes d = (x_now - x_pred) / (eta k),
the heading difference wrapped. Over the last phi such estimates it trims the tails (keeps the
middle fraction c) and bounds each part by |mean| + b * std: the norms of (dx, dy) for the
position part, the raw dtheta values for the heading part. The bound is clipped to the range the
network was trained on.

Until the history holds k + phi steps the estimator returns the upper end of the trained range:
the most disturbance the network knows, so the filter is at its most cautious while it waits.

A limit of eq. 13: the heading difference is wrapped, so a heading disturbance faster than
pi / (eta k) (pi / 2 rad/s for a 2 s rollout) aliases to a smaller one. The paper trains up to
2 rad/s; a shorter ``rollout_time`` raises the limit at the price of noisier estimates.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoundEstimate:
    """One estimate: ``bound`` (2,) (dbar_xy m/s, dbar_theta rad/s) as the network should read it.

    Attributes:
        raw: the bound before clipping to the trained range.
        clipped: whether clipping changed it.
        ready: False while the history is still filling (``bound`` is then the conservative default).
    """

    bound: np.ndarray
    raw: np.ndarray
    clipped: bool
    ready: bool


class DisturbanceEstimator:
    """Estimates the disturbance bound from estimated poses and applied twists.

    Args:
        control_period: eta (s).
        bound_lo, bound_hi: (2,) the trained range of (dbar_xy, dbar_theta).
        rollout_time: eta * k (s), paper 2.
        window_time: eta * phi (s), paper 2.
        middle_fraction: c, the central share of the sorted estimates kept (paper 0.8).
        std_factor: b (paper 2).
    """

    def __init__(
        self,
        control_period: float,
        bound_lo: np.ndarray,
        bound_hi: np.ndarray,
        rollout_time: float = 2.0,
        window_time: float = 2.0,
        middle_fraction: float = 0.8,
        std_factor: float = 2.0,
    ):
        if not control_period > 0:
            raise ValueError(f"control_period must be positive (s), got {control_period}")
        if not 0 < middle_fraction <= 1:
            raise ValueError(f"middle_fraction must lie in (0, 1], got {middle_fraction}")
        self.eta = float(control_period)
        self.k = max(1, round(rollout_time / self.eta))
        self.phi = max(1, round(window_time / self.eta))
        self.bound_lo = np.asarray(bound_lo, dtype=np.float64)
        self.bound_hi = np.asarray(bound_hi, dtype=np.float64)
        if (
            self.bound_lo.shape != (2,)
            or self.bound_hi.shape != (2,)
            or np.any(self.bound_lo > self.bound_hi)
        ):
            raise ValueError(f"bound range must be two (2,) arrays with lo <= hi, got {bound_lo}, {bound_hi}")
        self.middle_fraction = middle_fraction
        self.std_factor = std_factor
        self._states: deque[np.ndarray] = deque(maxlen=self.k + 1)
        self._twists: deque[np.ndarray] = deque(maxlen=self.k)
        self._estimates: deque[np.ndarray] = deque(maxlen=self.phi)

    @property
    def max_heading_rate(self) -> float:
        """The largest |dtheta| (rad/s) the wrapped rollout can tell apart: pi / (eta k)."""
        return math.pi / (self.eta * self.k)

    def reset(self) -> None:
        """Forgets the history (after a relocalisation, say)."""
        self._states.clear()
        self._twists.clear()
        self._estimates.clear()

    def update(self, state: np.ndarray, applied_twist: np.ndarray | None) -> BoundEstimate:
        """Adds the pose estimate ``state`` (3,) and the twist (2,) applied since the last update.

        ``applied_twist`` is None on the first call (nothing was applied before it).
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (3,):
            raise ValueError(f"state must have shape (3,), got {state.shape}")
        if applied_twist is not None:
            twist = np.asarray(applied_twist, dtype=np.float64)
            if twist.shape != (2,):
                raise ValueError(f"applied_twist must have shape (2,), got {twist.shape}")
            self._twists.append(twist)
        elif self._states:
            raise ValueError("applied_twist may only be None on the first update")
        self._states.append(state)
        if len(self._states) == self.k + 1 and len(self._twists) == self.k:
            self._estimates.append(self._one_estimate())
        if len(self._estimates) < self.phi:
            return BoundEstimate(self.bound_hi.copy(), self.bound_hi.copy(), False, False)
        raw = self._bound()
        bound = np.clip(raw, self.bound_lo, self.bound_hi)
        return BoundEstimate(bound, raw, bool(np.any(bound != raw)), True)

    def _one_estimate(self) -> np.ndarray:
        """d = (x_now - x_pred) / (eta k) (3,) from the Euler rollout of the recorded twists."""
        start, now = self._states[0], self._states[-1]
        twists = np.asarray(self._twists)
        # theta before each step: theta_0 + eta * (w_0 + ... + w_{j-1})
        headings = start[2] + self.eta * np.concatenate([[0.0], np.cumsum(twists[:-1, 1])])
        predicted = np.array(
            [
                start[0] + self.eta * np.sum(twists[:, 0] * np.cos(headings)),
                start[1] + self.eta * np.sum(twists[:, 0] * np.sin(headings)),
                start[2] + self.eta * np.sum(twists[:, 1]),
            ]
        )
        difference = now - predicted
        difference[2] = (difference[2] + math.pi) % (2 * math.pi) - math.pi
        return difference / (self.eta * self.k)

    def _bound(self) -> np.ndarray:
        estimates = np.asarray(self._estimates)
        return np.array(
            [
                self._trimmed_bound(np.hypot(estimates[:, 0], estimates[:, 1])),
                self._trimmed_bound(estimates[:, 2]),
            ]
        )

    def _trimmed_bound(self, values: np.ndarray) -> float:
        values = np.sort(values)
        cut = int(round(len(values) * (1 - self.middle_fraction) / 2))
        middle = values[cut : len(values) - cut] if len(values) > 2 * cut else values
        return float(abs(middle.mean()) + self.std_factor * middle.std())
