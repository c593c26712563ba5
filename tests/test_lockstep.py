"""Episodes in lockstep (``sim.benchmark.lockstep``) equal ``run_episode``'s, bit for bit.

One lockstep batch mixes scenes, planners, policies and every filter, with episodes that collide
early and drop out while others run on; each result must equal its serial run in outcome,
duration, every step array and every filter record. Equality is exact on any CPU by construction,
not by one machine's round-off: a lone episode goes through the lockstep engine's own functions
with a batch of one (``sim.episode.decide`` and ``follow``), and the simulator's network is
batch-invariant (``ValueFunction(batch_invariant=True)`` probes its CPU's packet at load).
"""

from __future__ import annotations

import importlib.util
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from ocr_vn.runtime import ValueFunction
from sim.benchmark.conditions import trial_condition
from sim.benchmark.lockstep import lockstep_results, run_lockstep
from sim.episode import batches, run_episode
from sim.filters import FILTERS
from sim.filters.grids import OracleGrids
from sim.filters.runtime import NoFilter
from sim.planners import PLANNERS
from sim.robots.disc import TRACKERS
from sim.types import EpisodeResult, EpisodeSpec

PILLAR = np.array([[0.0, 0.0, 0.8]])  # close ahead, so that every filter decides within the episode
START = (-1.6, 0.0, 0.0)
STEP_ARRAYS = ("poses", "nominal", "applied", "active", "clearance", "speed", "scans", "scan_poses")


@pytest.fixture(scope="module")
def value_function(exported_smoke: Path) -> ValueFunction:
    return ValueFunction.load(exported_smoke / "export" / "ocr_vn.onnx", batch_invariant=True)


ABS_DIR = str(Path(__file__).resolve().parents[1] / "docs" / "results" / "reference" / "abs")


def cells() -> list[EpisodeSpec]:
    """Every planner x disc policy x filter before the pillar (the ABS baseline's planner and
    filter on the agile tracker, beside none and ocr), and longer runs on a hard benchmark
    scene (its payload and friction, pose noise: the estimator fills and its bound moves)."""
    combinations = [
        (p, q, f) for p in PLANNERS for q in TRACKERS for f in FILTERS if p != "ABS" and f != "abs"
    ]
    combinations += [("ABS", "agile", f) for f in ("none", "ocr", "abs")]
    combinations += [(p, "agile", "abs") for p in ("PS", "NVE", "HMN")]
    short = [
        EpisodeSpec(PILLAR, planner=p, policy=q, filter=f, start=START, timeout=2.4, seed=3, abs_dir=ABS_DIR)
        for p, q, f in combinations
    ]
    hard = trial_condition(0, "hard", 2)
    base = EpisodeSpec(hard.obstacles, payload=hard.payload, friction=hard.friction, timeout=7.0, seed=2)
    long = [
        replace(base, planner=p, policy=q, filter=f, pose_noise=(0.01, 0.01, 0.005))
        for p in ("NVE", "HMN") for q in TRACKERS for f in ("ocr", "ocr_no_cal", "cbf", "none")
    ]  # fmt: skip
    long += [
        replace(base, planner="NVE", filter="ocr", objective="turn"),
        replace(base, filter="ocr_no_de", delta=0.2),
    ]
    return short + long


def assert_equal(serial: EpisodeResult, lockstep: EpisodeResult, spec: EpisodeSpec) -> None:
    cell = f"{spec.planner}/{spec.policy}/{spec.filter} over {len(spec.obstacles)} obstacles"
    assert (lockstep.outcome, lockstep.duration, lockstep.delta) == (
        serial.outcome,
        serial.duration,
        serial.delta,
    ), cell
    for name in STEP_ARRAYS:
        np.testing.assert_array_equal(
            getattr(lockstep, name), getattr(serial, name), err_msg=f"{cell}: {name}"
        )
    assert (lockstep.qpos is None) == (serial.qpos is None), cell  # only an articulated robot's
    if serial.qpos is not None:
        np.testing.assert_array_equal(lockstep.qpos, serial.qpos, err_msg=f"{cell}: qpos")
    assert len(lockstep.records) == len(serial.records), cell
    for a, b in zip(lockstep.records, serial.records, strict=True):
        for field in fields(a):
            np.testing.assert_array_equal(
                getattr(a, field.name), getattr(b, field.name), err_msg=f"{cell}: {field.name}"
            )
    np.testing.assert_equal(lockstep.metrics, serial.metrics, err_msg=cell)


def test_episodes_in_lockstep_equal_their_serial_runs(value_function: ValueFunction) -> None:
    specs, grids = cells(), OracleGrids()
    serial = [run_episode(spec, value_function, grids) for spec in specs]
    ended = [i for i, _ in lockstep_results(specs, value_function, grids)]
    assert sorted(ended) == list(range(len(specs))) and ended != sorted(ended)  # yielded as they end
    lockstep = run_lockstep(specs, value_function, grids)
    for spec, a, b in zip(specs, serial, lockstep, strict=True):
        assert_equal(a, b, spec)
    outcomes = {r.outcome for r in serial}
    # the batch held episodes that ended early (and dropped out) beside ones that ran to the timeout
    assert "timeout" in outcomes and outcomes & {"collision", "success"}, outcomes
    assert any(r.records and any(rec.active for rec in r.records) for r in serial)  # the filters intervened
    assert len({r.duration for r in serial}) > 2


def test_a_filter_that_overrides_only_its_lone_call_is_refused() -> None:
    """A subclass's own ``__call__`` would never run in a batch that goes through its parent's
    ``decide_many``; a class without ``decide_many`` has no batch at all: both are refused."""

    class Louder(NoFilter):
        def __call__(self, nominal, observation):
            return super().__call__(2 * nominal, observation)

    class Alone:
        delta = None

        def __call__(self, nominal, observation):
            return nominal, False, None

    with pytest.raises(
        TypeError, match="overrides __call__ in Louder but inherits decide_many from NoFilter"
    ):
        batches([NoFilter(), Louder()], "decide_many")
    with pytest.raises(TypeError, match="Alone has no decide_many"):
        batches([Alone()], "decide_many")
    assert batches([NoFilter(), NoFilter()], "decide_many") == {NoFilter: [0, 1]}


def random_queries(value_function: ValueFunction, count: int, seed: int) -> tuple[np.ndarray, ...]:
    """``count`` valid rows of (state (count, 3), bound (count, 2), scan (count, num_rays))."""
    rng, spec = np.random.default_rng(seed), value_function.spec
    return (
        rng.uniform(-1.0, 1.0, (count, 3)),
        rng.uniform(spec.disturbance_lo, spec.disturbance_hi, (count, 2)),
        rng.uniform(spec.lidar.min_range, spec.lidar.max_range, (count, spec.lidar.num_rays)),
    )


def test_the_network_rows_of_a_batch_equal_single_queries(value_function: ValueFunction) -> None:
    """With ``batch_invariant`` (the simulator's), a row's V and gradient are the same bits alone
    and in batches of any size, at any position, on any CPU: the packet is probed on the machine
    (a batch of 23 rows ends short of a packet, where unpadded rows take the scalar loop)."""
    count = 23
    state, bound, scan = random_queries(value_function, count, seed=5)
    value, grad = value_function(state, bound, scan)
    assert value_function.packet in (1, 2, 4, 8, 16) and value.shape == (count,) and grad.shape == (count, 3)
    shifted_value, shifted_grad = value_function(state[1:6], bound[1:6], scan[1:6])  # other lanes, a tail
    assert np.array_equal(shifted_value, value[1:6]) and np.array_equal(shifted_grad, grad[1:6])
    for i in range(count):
        one_value, one_grad = value_function(state[i], bound[i], scan[i])
        assert value[i] == one_value and np.array_equal(grad[i], one_grad), i


def test_the_robot_runs_a_lone_query_as_one_row_and_agrees_with_a_batch(exported_smoke: Path) -> None:
    """The robot's default (no batch invariance) runs a lone query as one row; its V and gradient
    are a batch's row to float32 round-off (a few ulp), far under the rows' spread, so a shifted or
    mixed-up row would fail."""
    robot = ValueFunction.load(exported_smoke / "export" / "ocr_vn.onnx")
    assert not robot.batch_invariant and robot.packet == 1
    count = 23
    state, bound, scan = random_queries(robot, count, seed=6)
    value, grad = robot(state, bound, scan)
    assert np.ptp(value) > 1e-2  # the rows differ by far more than the tolerance below
    for i in range(count):
        one_value, one_grad = robot(state[i], bound[i], scan[i])
        assert abs(float(one_value) - float(value[i])) <= 4 * np.spacing(
            np.float32(max(1.0, abs(value[i])))
        ), i
        np.testing.assert_allclose(one_grad, grad[i], rtol=1e-5, atol=1e-5, err_msg=str(i))


def test_a_go1_episode_in_lockstep_equals_its_serial_run(value_function: ValueFunction) -> None:
    if importlib.util.find_spec("mujoco_playground") is None:
        pytest.skip("the Go1 model needs `pip install --no-deps playground==0.2.0`")
    specs = [
        EpisodeSpec(PILLAR, planner="NVE", policy=policy, filter="ocr", start=START, timeout=1.0)
        for policy in ("go1", "agile")
    ]
    serial = [run_episode(spec, value_function) for spec in specs]
    for spec, a, b in zip(specs, serial, run_lockstep(specs, value_function), strict=True):
        assert_equal(a, b, spec)
