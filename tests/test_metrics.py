"""The paper's metrics (section VI-C) and HMN's, on hand-made episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocr_vn.runtime import FilterRecord
from sim.benchmark.runner import aggregate
from sim.episode import episode_metrics
from sim.types import EpisodeResult

PERIOD = 0.02


def hand_made(poses, nominal, applied, active, clearance, speed, records=()) -> EpisodeResult:
    steps = len(poses)
    return EpisodeResult(
        outcome="success",
        duration=steps * PERIOD,
        poses=np.asarray(poses, dtype=float),
        nominal=np.asarray(nominal, dtype=float),
        applied=np.asarray(applied, dtype=float),
        active=np.asarray(active, dtype=bool),
        clearance=np.asarray(clearance, dtype=float),
        speed=np.asarray(speed, dtype=float),
        scans=np.full((steps, 100), 10.0),
        scan_poses=np.asarray(poses, dtype=float),
        records=list(records),
    )


def record(active: bool, clipped: bool) -> FilterRecord:
    return FilterRecord(
        0.0, 0.1, np.zeros(2), active, 0.0, 0, clipped, turn=0, blocked=False, grad=np.zeros(3)
    )


def test_q_bar_is_the_trials_minimum_distance_and_the_mean_over_successful_trials() -> None:
    # a pass by an obstacle: the clearance dips to 0.15 m and recovers; its mean is 0.6 m
    clearance = [1.0, 0.6, 0.15, 0.6, 1.0, 1.25]
    poses = [[x, 0.0, 0.0] for x in np.arange(6) * 0.04]
    result = hand_made(poses, [[2, 0]] * 6, [[2, 0]] * 6, [False] * 6, clearance, [2.0] * 6)
    metrics = episode_metrics(result, PERIOD)
    assert metrics["q_bar"] == pytest.approx(0.15)
    assert metrics["v_bar"] == pytest.approx(0.2 / 0.12)
    rows = [
        {"difficulty": "hard", "planner": "NVE", "policy": "agile", "filter": "ocr", "delta": 1.0,
         "outcome": outcome, "v_bar": 1.0, "r_bar": 0.0, "q_bar": q}
        for outcome, q in (("success", 0.15), ("success", 0.35), ("collision", -0.01), ("timeout", 0.9))
    ]  # fmt: skip
    assert aggregate(rows)[0]["q_bar"] == pytest.approx(0.25)  # successful trials only


def test_the_hmn_metrics_on_a_hand_made_record() -> None:
    # steps 0-2 pass the operator's command; 3-5 the filter replaces it; 6 passes; 7 replaces
    nominal = [[2.0, 0.0]] * 8
    applied = [[2.0, 0.0]] * 3 + [[0.5, 0.0], [2.0, 2.0], [1.0, 1.0]] + [[2.0, 0.0], [2.0, 0.0]]
    active = [False, False, False, True, True, True, False, True]  # the last replaces it by itself
    result = hand_made(
        [[0.0, 0.0, 0.0]] * 8, nominal, applied, active, [1.0] * 8, [1.0] * 8,
        [record(a, clipped=t in (1, 2)) for t, a in enumerate(active)],
    )  # fmt: skip
    metrics = episode_metrics(result, PERIOD)
    assert metrics["first_intervention"] == pytest.approx(3 * PERIOD)
    assert metrics["deviation"] == pytest.approx((1.5 + 2.0 + math.hypot(1.0, 1.0) + 0.0) / 4)
    assert metrics["r_bar"] == pytest.approx(0.5)
    assert metrics["clipped"] == pytest.approx(2 / 8)
    passive = hand_made([[0.0, 0.0, 0.0]] * 2, nominal[:2], nominal[:2], [False] * 2, [1.0] * 2, [1.0] * 2)
    metrics = episode_metrics(passive, PERIOD)
    assert math.isnan(metrics["first_intervention"]) and math.isnan(metrics["deviation"])
    assert math.isnan(metrics["clipped"])  # no records: the filter has no bound


def test_stalls_are_slow_steps_while_the_nominal_asks_to_drive() -> None:
    nominal = [[2.0, 0.0], [2.0, 0.0], [0.3, 0.0], [0.6, 0.0], [2.0, 0.0]]
    speed = [0.01, 0.04, 0.0, 0.2, 0.049]  # 0, 1 and 4 stall; 2 asks for little; 3 moves
    result = hand_made([[0.0, 0.0, 0.0]] * 5, nominal, nominal, [True] * 5, [1.0] * 5, speed)
    assert episode_metrics(result, PERIOD)["stall"] == pytest.approx(3 / 5)
