"""Online disturbance-bound estimation (paper eq. 13-14; docs/export.md).

Every control period eta, the estimator rolls the disturbance-free model (Euler) forward from
the state k steps back with the twists applied since, and takes d = (x_now - x_pred) / (eta k),
the heading difference wrapped. Over the last phi such estimates it trims the tails (keeps the
middle fraction c) and bounds each part by ``|mean| + b * std``: the norms of (dx, dy) for the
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
from dataclasses import dataclass

import numpy as np

from ocr_vn.utils import wrap_angle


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
        for name, value in (("rollout_time", rollout_time), ("window_time", window_time)):
            if not value > 0:
                raise ValueError(f"{name} must be a positive time in s, got {value}")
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
        # preallocated ring buffers: a control loop's step then allocates nothing for the history
        self._states = np.empty((self.k + 1, 3))  # the last k + 1 poses, slot i % (k + 1)
        # twist i lies in columns i % k and i % k + k, so the last k in order are one contiguous
        # slice; rows v and w, so each is contiguous too
        self._twists = np.empty((2, 2 * self.k))
        self._v, self._w = self._twists  # views of the two rows
        self._estimates = np.empty((2, self.phi))  # rows: ||(dx, dy)||, dtheta (order is irrelevant)
        self._headings = np.empty(self.k)
        self._lo, self._hi = self.bound_lo.tolist(), self.bound_hi.tolist()
        self._cut = int(round(self.phi * (1 - middle_fraction) / 2))
        if self.phi <= 2 * self._cut:
            self._cut = 0
        self.reset()

    @property
    def max_heading_rate(self) -> float:
        """The largest ``|dtheta|`` (rad/s) the wrapped rollout can tell apart, pi / (eta k)."""
        return math.pi / (self.eta * self.k)

    def reset(self) -> None:
        """Forgets the history (after a relocalisation, say)."""
        self._num_states = self._num_twists = self._num_estimates = 0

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
            slot, (v, w) = self._num_twists % self.k, twist.tolist()
            self._v[slot] = self._v[slot + self.k] = v
            self._w[slot] = self._w[slot + self.k] = w
            self._num_twists += 1
        elif self._num_states:
            raise ValueError("applied_twist may only be None on the first update")
        self._states[self._num_states % (self.k + 1)] = state
        self._num_states += 1
        if self._num_states >= self.k + 1 and self._num_twists >= self.k:
            dx, dy, dtheta = self._one_estimate()
            slot = self._num_estimates % self.phi
            self._estimates[0, slot], self._estimates[1, slot] = math.hypot(dx, dy), dtheta
            self._num_estimates += 1
        if self._num_estimates < self.phi:
            return BoundEstimate(self.bound_hi.copy(), self.bound_hi.copy(), False, False)
        raw = self._bound()
        bound = [min(max(r, lo), hi) for r, lo, hi in zip(raw, self._lo, self._hi, strict=True)]
        return BoundEstimate(np.array(bound), np.array(raw), bound != raw, True)

    def _one_estimate(self) -> tuple[float, float, float]:
        """d = (x_now - x_pred) / (eta k) from the Euler rollout of the recorded twists."""
        k, eta = self.k, self.eta
        now_x, now_y, now_theta = self._states[(self._num_states - 1) % (k + 1)].tolist()
        start_x, start_y, start_theta = self._states[self._num_states % (k + 1)].tolist()  # k steps back
        first = self._num_twists % k
        v, w = self._v[first : first + k], self._w[first : first + k]  # the last k, oldest first
        # theta before each step: theta_0 + eta * (w_0 + ... + w_{j-1}); the ufuncs themselves, since
        # their method wrappers (cumsum, sum) cost more than the arithmetic on k = 100 elements
        headings = self._headings
        headings[0] = 0.0
        np.add.accumulate(w[:-1], out=headings[1:])
        np.multiply(headings, eta, out=headings)
        np.add(headings, start_theta, out=headings)
        predicted_x = start_x + eta * float(v @ np.cos(headings))
        predicted_y = start_y + eta * float(v @ np.sin(headings))
        predicted_theta = start_theta + eta * float(np.add.reduce(w))
        dtheta = wrap_angle(now_theta - predicted_theta)
        scale = eta * k
        return (now_x - predicted_x) / scale, (now_y - predicted_y) / scale, dtheta / scale

    def _bound(self) -> list[float]:
        """|mean| + b std of the middle fraction of each row of the window's estimates, [xy, theta]."""
        middle = np.sort(self._estimates, axis=1)[:, self._cut : self.phi - self._cut]
        count = middle.shape[1]
        mean = np.add.reduce(middle, axis=1) / count
        spread = middle - mean[:, None]
        variance = np.add.reduce(spread * spread, axis=1) / count
        return [
            abs(m) + self.std_factor * math.sqrt(var)
            for m, var in zip(mean.tolist(), variance.tolist(), strict=True)
        ]
