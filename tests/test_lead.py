"""The lead for a robot that follows its commands late (``ocr_vn.runtime.lead``): its prediction,
and the filters that read the value at the pose it predicts."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ocr_vn.runtime import MotionLead, ValueFunction, motion_lead
from ocr_vn.spec import DeploymentSpec
from ocr_vn.utils import wrap_angle
from sim.episode import Episode
from sim.filters import FilterContext, filter_kind
from sim.filters.grids import OracleGrids
from sim.filters.oracle import ExactValue
from sim.robots import POLICIES, PolicyKind
from sim.types import EpisodeSpec, Observation

V, W, DT = 0.8, 0.6, 0.02  # a unicycle's constant twist (m/s, rad/s) and control period (s)
PILLAR = np.array([[0.0, 0.0, 0.8]])


def arc(start: np.ndarray, t: float) -> np.ndarray:
    """(3,) the pose reached from ``start`` after t s at the constant twist (V, W)."""
    x, y, theta = start
    return np.array(
        [
            x + V / W * (math.sin(theta + W * t) - math.sin(theta)),
            y - V / W * (math.cos(theta + W * t) - math.cos(theta)),
            theta + W * t,
        ]
    )


def test_the_lead_repeats_the_last_steps_of_motion_exactly_on_an_arc() -> None:
    lead = MotionLead(5)
    world_start = np.array([1.0, -2.0, 0.7])
    other_frame_start = np.array([-0.3, 0.4, -2.5])  # the same robot's pose in another frame
    for k in range(12):
        lead.update(arc(world_start, k * DT))
        predicted = lead.advance(arc(other_frame_start, k * DT))
        # nothing is predicted until the lead's span of motion has been seen
        expected = arc(other_frame_start, (k + 5 if k >= 5 else k) * DT)
        np.testing.assert_allclose(predicted, expected, atol=1e-12)
    lead.reset()
    lead.update(world_start)
    np.testing.assert_array_equal(lead.advance(other_frame_start), other_frame_start)


def test_headings_wrapped_across_pi_give_the_same_prediction_wrapped() -> None:
    """Poses wrapped to [-pi, pi), as every estimate is, turning through +-pi: the predicted motion
    is the unwrapped one's, and the predicted heading is wrapped."""
    lead = MotionLead(5)
    start = np.array([0.0, 0.0, math.pi - 0.1])  # crosses pi within 0.17 s at W
    for k in range(15):
        pose = arc(start, k * DT)
        lead.update(np.array([pose[0], pose[1], wrap_angle(float(pose[2]))]))
        predicted = lead.advance(np.array([pose[0], pose[1], wrap_angle(float(pose[2]))]))
        expected = arc(start, (k + 5 if k >= 5 else k) * DT)
        np.testing.assert_allclose(predicted[:2], expected[:2], atol=1e-12)
        assert -math.pi <= predicted[2] < math.pi
        assert abs(wrap_angle(float(predicted[2] - expected[2]))) < 1e-12


def test_the_lead_is_whole_control_periods_and_none_for_zero() -> None:
    assert motion_lead(0.0, DT) is None
    assert motion_lead(0.5, DT).steps == 25
    assert motion_lead(0.01, DT).steps == 1  # half a period rounds up
    with pytest.raises(ValueError, match="control_period must be positive"):
        motion_lead(0.5, 0.0)
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="lead must be a time >= 0"):
            motion_lead(bad, DT)
    with pytest.raises(ValueError, match="at least|>= 1"):
        MotionLead(0)
    with pytest.raises(ValueError, match="lead must be a time >= 0"):
        PolicyKind(None, None, None, 1.0, 0.3, lead=-0.5)


def test_the_lagging_policies_have_a_lead_and_the_agile_disc_none() -> None:
    leads = {"agile": 0.0, "smooth": 0.2, "go1": 0.5, "go1_slow": 0.5, "go1_true_state": 0.5}
    assert {name: kind.lead for name, kind in POLICIES.items()} == leads


@pytest.mark.parametrize("filter_name", ["ocr", "ocr_no_de", "ocr_no_cal", "oracle", "oracle_fixed"])
def test_an_episode_s_filter_reads_its_policy_s_lead(filter_name: str, smoke_model: Path) -> None:
    value_function = ValueFunction.load(smoke_model)
    for policy, steps in (("smooth", 10), ("agile", None)):  # 0.2 s and 0 at 50 Hz
        episode = Episode(EpisodeSpec(PILLAR, policy=policy, filter=filter_name), value_function)
        lead = episode.filter.safety.lead
        assert (None if lead is None else lead.steps) == steps, (policy, filter_name)


def test_the_oracle_reads_the_exact_value_at_the_true_pose_it_predicts() -> None:
    """With a lead, the oracle's V and dV/dx_r are the exact value's at the true pose moved by the
    estimated motion; the estimate here is off the truth by a constant offset and rotation."""
    spec = EpisodeSpec(PILLAR, filter="oracle", start=(-2.0, -0.4, 0.2))
    grids = OracleGrids()
    true_start = np.array(spec.start)
    estimated_start = np.array([0.5, 3.0, 1.4])  # the estimate's own frame: only its motion matters
    true_pose = {"now": true_start}
    context = FilterContext(spec, DeploymentSpec(), None, grids, lambda: true_pose["now"], lead=0.1)
    oracle = filter_kind("oracle").build(context)
    reference = ExactValue(PILLAR, DeploymentSpec(), grids)
    steps = round(0.1 / DT)
    applied = None
    for k in range(steps + 4):
        true_pose["now"] = arc(true_start, k * DT)
        estimate = arc(estimated_start, k * DT)
        observation = Observation(estimate, np.full(100, 6.0), 0.0, estimate, applied)
        decision = oracle(np.array([V, W]), observation)
        applied = np.array([V, W])
        ahead = (k + steps if k >= steps else k) * DT
        predicted_true, predicted_relative = arc(true_start, ahead), arc(estimated_start, ahead)
        reference.locate(predicted_true, predicted_relative)
        value, grad = reference(predicted_relative, decision.record.bound, np.zeros(100))
        assert decision.record.value == pytest.approx(value, abs=1e-9)
        np.testing.assert_allclose(decision.record.grad, grad, atol=1e-9)
