"""The disturbance-bound estimator of eq. 13-14 on synthetic trajectories (docs/export.md)."""

from __future__ import annotations

import numpy as np
import pytest

from ocr_vn.runtime import DisturbanceEstimator

ETA = 0.02  # 50 Hz
LO, HI = np.array([0.0, 0.0]), np.array([1.0, 2.0])


def drive(estimator: DisturbanceEstimator, disturbance, steps: int, noise: float = 0.0, seed: int = 0):
    """Integrates x' = f(x, twist) + d with random twists; returns every estimate."""
    rng = np.random.default_rng(seed)
    state = np.zeros(3)
    applied = None
    estimates = []
    for i in range(steps):
        measured = state + rng.normal(0, noise, 3)
        estimates.append(estimator.update(measured, applied))
        twist = np.array([rng.uniform(0, 2), rng.uniform(-2, 2)])
        d = disturbance(i)
        state = state + ETA * (
            np.array([twist[0] * np.cos(state[2]), twist[0] * np.sin(state[2]), twist[1]]) + d
        )
        applied = twist
    return estimates


def test_recovers_a_constant_disturbance() -> None:
    last = drive(DisturbanceEstimator(ETA, LO, HI), lambda i: np.array([0.3, -0.2, 0.0]), steps=250)[-1]
    assert last.ready and not last.clipped
    np.testing.assert_allclose(last.bound, [np.hypot(0.3, -0.2), 0.0], atol=1e-9)
    # a heading disturbance is recovered exactly; the open-loop rollout then also drifts in
    # position (its heading lags the true one), which the position part reports, as eq. 13 does
    last = drive(DisturbanceEstimator(ETA, LO, HI), lambda i: np.array([0.0, 0.0, 0.5]), steps=250)[-1]
    assert last.bound[1] == pytest.approx(0.5, abs=1e-9)
    assert last.bound[0] > 0.05


def test_recovers_it_through_pose_noise() -> None:
    estimator = DisturbanceEstimator(ETA, LO, HI)
    d = np.array([0.4, 0.1, 0.0])
    bounds = np.array([e.bound for e in drive(estimator, lambda i: d, steps=600, noise=0.01)[300:]])
    truth = np.array([np.hypot(0.4, 0.1), 0.0])
    # noise of 1 cm over a 2 s rollout shifts each estimate by about 0.007; b = 2 std on top
    assert np.all(bounds >= truth - 0.02)
    assert np.all(bounds <= truth + 0.05)


def test_conservative_until_the_history_fills() -> None:
    estimator = DisturbanceEstimator(ETA, LO, HI)
    estimates = drive(estimator, lambda i: np.zeros(3), steps=estimator.k + estimator.phi + 1)
    for e in estimates[: estimator.k + estimator.phi - 1]:
        assert not e.ready
        np.testing.assert_array_equal(e.bound, HI)
    assert estimates[-1].ready
    np.testing.assert_allclose(estimates[-1].bound, [0.0, 0.0], atol=1e-9)


def test_adapts_to_a_step_change_within_the_window() -> None:
    estimator = DisturbanceEstimator(ETA, LO, HI)
    change = 300
    estimates = drive(
        estimator, lambda i: np.array([0.1, 0.0, 0.0]) if i < change else np.array([0.0, 0.6, 0.0]), 700
    )
    np.testing.assert_allclose(estimates[change].bound, [0.1, 0.0], atol=1e-9)
    # the rollout (k) and the trimmed window (phi) together hold the old disturbance at most k + phi steps
    settled = estimates[change + estimator.k + estimator.phi + 1]
    np.testing.assert_allclose(settled.bound, [0.6, 0.0], atol=1e-9)
    assert estimates[change + estimator.k // 2].bound[0] > 0.1  # already moving


def test_clips_to_the_trained_range_and_says_so() -> None:
    last = drive(DisturbanceEstimator(ETA, LO, HI), lambda i: np.array([1.5, 0.0, 0.0]), steps=250)[-1]
    assert last.clipped
    np.testing.assert_allclose(last.bound, [1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(last.raw, [1.5, 0.0], atol=1e-9)
    narrow = DisturbanceEstimator(ETA, LO, np.array([1.0, 1.0]))
    last = drive(narrow, lambda i: np.array([0.0, 0.0, 1.4]), steps=250)[-1]
    assert last.clipped and last.bound[1] == 1.0 and last.raw[1] == pytest.approx(1.4)


def test_heading_disturbance_aliases_beyond_pi_over_the_rollout() -> None:
    # the wrapped heading difference cannot tell 3 rad/s over 2 s (6 rad) from 6 - 2 pi rad
    estimator = DisturbanceEstimator(ETA, LO, HI)
    last = drive(estimator, lambda i: np.array([0.0, 0.0, 3.0]), steps=250)[-1]
    assert last.bound[1] == pytest.approx(abs(6.0 - 2 * np.pi) / 2, abs=1e-9)
    assert estimator.max_heading_rate == pytest.approx(np.pi / 2)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="control_period"):
        DisturbanceEstimator(0.0, LO, HI)
    with pytest.raises(ValueError, match="rollout_time must be a positive time in s, got 0.0"):
        DisturbanceEstimator(ETA, LO, HI, rollout_time=0.0)
    with pytest.raises(ValueError, match="window_time must be a positive time in s, got -1"):
        DisturbanceEstimator(ETA, LO, HI, window_time=-1)
    estimator = DisturbanceEstimator(ETA, LO, HI)
    with pytest.raises(ValueError, match=r"state must have shape \(3,\)"):
        estimator.update(np.zeros(2), None)
    estimator.update(np.zeros(3), None)
    with pytest.raises(ValueError, match="only be None on the first"):
        estimator.update(np.zeros(3), None)


def reference_bound(states: list, twists: list, k: int, phi: int, c: float, b: float) -> np.ndarray:
    """Eq. 13-14 from the whole history: the last phi rollouts over k steps, trimmed, |mean| + b std."""
    estimates = []
    for end in range(len(states) - phi, len(states)):
        x = states[end - k].copy()
        for twist in twists[end - k : end]:
            x = x + ETA * np.array([twist[0] * np.cos(x[2]), twist[0] * np.sin(x[2]), twist[1]])
        d = states[end] - x
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        estimates.append(d / (ETA * k))
    estimates = np.array(estimates)
    cut = int(round(phi * (1 - c) / 2))
    bound = []
    for values in (np.hypot(estimates[:, 0], estimates[:, 1]), estimates[:, 2]):
        middle = np.sort(values)[cut : phi - cut]
        bound.append(abs(middle.mean()) + b * middle.std())
    return np.array(bound)


def test_ring_buffers_match_the_whole_history_across_wraps_and_a_reset() -> None:
    estimator = DisturbanceEstimator(ETA, LO, HI, rollout_time=0.5, window_time=0.3, middle_fraction=0.7)
    k, phi = estimator.k, estimator.phi
    rng = np.random.default_rng(7)
    states, twists, state, applied = [], [], np.zeros(3), None
    for i in range(400):
        if i == 150:  # a relocalisation: the history starts again
            estimator.reset()
            states, twists, applied = [], [], None
        measured = state + rng.normal(0, 0.02, 3)
        estimate = estimator.update(measured, applied)
        states.append(measured)
        if len(states) >= k + phi:
            assert estimate.ready
            np.testing.assert_allclose(
                estimate.raw, reference_bound(states, twists, k, phi, 0.7, 2.0), atol=1e-12
            )
        else:
            assert not estimate.ready
        applied = np.array([rng.uniform(0, 2), rng.uniform(-2, 2)])
        twists.append(applied)
        state = state + ETA * np.array(
            [applied[0] * np.cos(state[2]), applied[0] * np.sin(state[2]), applied[1]]
        )
        state = state + ETA * rng.normal(0, 0.3, 3)
