"""Closed loop through the node: MuJoCo episodes whose robot talks to the node over memq://.

The node enters an episode as one more filter (``sim.filters.FILTERS``, registered here for the
test): ``ocr_node.link.NodeFilter`` publishes the episode's pose estimate, scans and nominal twist
and applies the node's safe twist. The sim API used: ``sim.types.EpisodeSpec``,
``sim.episode.run_episode`` and the filter registry with its ``FilterKind`` and
``FilterContext`` (spec, deployment, value function).
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import lcm
import numpy as np
import pytest

from ocr_node.link import NodeFilter, RobotLink, in_process_filter
from ocr_node.node import Limits, SafetyNode
from ocr_node.ocr_lcm import status_t
from ocr_node.replay import read_scans, replay_log
from ocr_vn.runtime import ValueFunction
from sim.episode import run_episode
from sim.filters import FILTERS, FilterKind
from sim.types import EpisodeSpec

PILLAR = np.array([[0.0, 0.0, 0.8]])  # head-on ahead of the start: the filter has to act
START = (-1.6, 0.0, 0.0)
FAR = (-5.0, 0.0, 0.0)  # the benchmark's start: 3.4 m of open floor before the pillar
DROPOUT = (0.6, 1.1)  # s without scans in the recorded episode


@pytest.fixture(scope="module")
def value_function(smoke_model: Path) -> ValueFunction:
    return ValueFunction.load(smoke_model)


class DroppingLink(RobotLink):
    """A robot link whose LiDAR goes silent for scans taken within ``DROPOUT``."""

    def send_scan(self, utime: int, ranges: np.ndarray) -> None:
        if not DROPOUT[0] <= utime / 1e6 < DROPOUT[1]:
            super().send_scan(utime, ranges)


def register_node_filter(monkeypatch, record: Path | None = None, link=RobotLink) -> list[NodeFilter]:
    """Registers filter ``ocr_node``: the runtime's ``ocr`` filter, in a node behind memq://.

    ``record`` writes every message of the episode to an event log. Returns the filters built.
    """
    built: list[NodeFilter] = []

    def build(context) -> NodeFilter:
        spec = context.spec
        built.append(
            in_process_filter(
                context.value_function,
                spec.control_period,
                spec.objective,
                spec.delta,
                context.deployment.control,
                link,
                record,
                context.lead,
            )  # fmt: skip
        )
        return built[-1]

    monkeypatch.setitem(FILTERS, "ocr_node", FilterKind(build, needs_model=True, takes_delta=True))
    return built


@pytest.mark.parametrize(
    ("policy", "objective", "pose_noise"),
    [
        ("agile", "paper", (0.0, 0.0, 0.0)),
        ("agile", "turn", (0.02, 0.02, 0.01)),
        ("go1", "paper", (0.0, 0.0, 0.0)),
    ],
)
def test_an_episode_through_the_node_is_the_episode_through_the_runtime(
    value_function: ValueFunction, monkeypatch, policy: str, objective: str, pose_noise: tuple
) -> None:
    if policy == "go1" and importlib.util.find_spec("mujoco_playground") is None:
        pytest.skip("the Go1 model needs `pip install --no-deps playground==0.2.0`")
    register_node_filter(monkeypatch)
    spec = EpisodeSpec(
        PILLAR, planner="NVE", policy=policy, filter="ocr", start=START, timeout=4.0, objective=objective,
        pose_noise=pose_noise,
    )  # fmt: skip
    direct = run_episode(spec, value_function)
    through = run_episode(replace(spec, filter="ocr_node"), value_function)
    assert direct.active.any(), "the episode must make the filter decide something"
    assert (through.outcome, through.duration) == (direct.outcome, direct.duration)
    for name in ("poses", "nominal", "applied", "active", "clearance"):
        np.testing.assert_array_equal(getattr(through, name), getattr(direct, name), err_msg=name)
    for name in ("value", "active", "slack", "turn", "blocked"):
        assert [getattr(r, name) for r in through.records] == [getattr(r, name) for r in direct.records], name
    np.testing.assert_array_equal(through.bounds, direct.bounds)
    assert through.delta == direct.delta


def test_a_recorded_episode_replays_to_its_commands_and_its_dropout_stops_it(
    value_function: ValueFunction, monkeypatch, tmp_path: Path
) -> None:
    """The episode's messages, recorded as lcm-logger would, replay through a fresh node to the
    same commands; the LiDAR dropout in it stops the robot within a period of the scan limit."""
    log = tmp_path / "episode.lcmlog"
    built = register_node_filter(monkeypatch, record=log, link=DroppingLink)
    spec = EpisodeSpec(PILLAR, planner="NVE", filter="ocr_node", start=FAR, timeout=3.0)
    result = run_episode(spec, value_function)
    (node_filter,) = built
    node_filter.close()
    recorded = [e.data for e in lcm.EventLog(str(log)) if e.channel == "SAFE_COMMAND"]
    assert len(recorded) == len(result.applied) == len(node_filter.statuses)
    outputs = replay_log(log, SafetyNode.from_model(value_function, spec.control_period))
    assert [t.encode() for t in outputs.twists] == recorded
    np.testing.assert_array_equal([(t.v, t.w) for t in outputs.twists], result.applied)
    stale = [i for i, s in enumerate(outputs.statuses) if s.faults & status_t.SCAN_STALE]
    assert stale and all(outputs.statuses[i].stopped and not result.applied[i].any() for i in stale)
    last_scan = max(s.utime for s in read_scans(log) if s.utime < DROPOUT[0] * 1e6)
    late = (outputs.statuses[stale[0]].utime - last_scan) / 1e6 - Limits().scan
    assert 0 < late <= spec.control_period + 1e-9
    assert not outputs.statuses[stale[-1] + 1].stopped  # the first scan after the dropout: going on
