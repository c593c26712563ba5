"""Every registered planner x policy x filter runs a short episode (shapes, finiteness, determinism)."""

from __future__ import annotations

import importlib.util
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from data.failure import signed_distance
from ocr_vn.runtime import ValueFunction
from ocr_vn.runtime.filter import OBJECTIVES
from ocr_vn.spec import ControlBox
from sim.apps.episode import episode_from_config
from sim.benchmark.conditions import trial_condition
from sim.benchmark.spec import BenchmarkSpec
from sim.episode import Episode, episode_result, run_episode
from sim.filters import FILTERS
from sim.filters.grids import OracleGrids
from sim.planners import PLANNERS
from sim.robots import POLICIES
from sim.types import OUTCOMES, EpisodeResult, EpisodeSpec

# close in front of a pillar, so that every filter has something to decide within the episode
REFERENCE_ABS = Path(__file__).resolve().parents[1] / "docs" / "results" / "reference" / "abs"
PILLAR = np.array([[0.0, 0.0, 0.8]])
START = (-1.6, 0.0, 0.0)
STEP_ARRAYS = ("poses", "nominal", "applied", "active", "clearance", "speed", "scans", "scan_poses")


@pytest.fixture(scope="module")
def value_function(exported_smoke: Path) -> ValueFunction:
    return ValueFunction.load(exported_smoke / "export" / "ocr_vn.onnx")


@pytest.fixture(scope="module")
def grids() -> OracleGrids:
    """One cache for the module: the oracles' grids of the pillar are solved once, not per case."""
    return OracleGrids()


def needs_go1(policy: str) -> None:
    if policy == "go1" and importlib.util.find_spec("mujoco_playground") is None:
        pytest.skip("the Go1 model needs `pip install --no-deps playground==0.2.0`")


def combinations() -> list[tuple[str, str, str]]:
    """Every planner x policy x filter, but for the ABS baseline's planner and filter, which read
    one network of the disc: ABS under every filter and abs behind every planner on the agile
    tracker, and ABS with no filter on every other policy."""
    every = [(p, q, f) for p in PLANNERS for q in POLICIES for f in FILTERS if p != "ABS" and f != "abs"]
    every += [("ABS", "agile", f) for f in FILTERS] + [(p, "agile", "abs") for p in ("PS", "NVE", "HMN")]
    return every + [("ABS", q, "none") for q in POLICIES if q != "agile"]


@pytest.mark.parametrize(("planner", "policy", "filter_name"), combinations())
def test_every_combination_runs_a_short_deterministic_episode(
    planner: str, policy: str, filter_name: str, value_function: ValueFunction, grids: OracleGrids
) -> None:
    needs_go1(policy)
    spec = EpisodeSpec(
        PILLAR, planner=planner, policy=policy, filter=filter_name, start=START, timeout=0.6,
        abs_dir=str(REFERENCE_ABS),
    )  # fmt: skip
    first, second = run_episode(spec, value_function, grids), run_episode(spec, value_function, grids)
    steps = len(first.poses)
    assert first.outcome in OUTCOMES and 0 < steps <= 30
    rays = value_function.spec.lidar.num_rays
    shapes = {"poses": (3,), "nominal": (2,), "applied": (2,), "active": (), "clearance": (), "speed": ()}
    shapes |= {"scans": (rays,), "scan_poses": (3,)}
    for name in STEP_ARRAYS:
        array = getattr(first, name)
        assert array.shape == (steps, *shapes[name]), name
        assert np.all(np.isfinite(array)), name
        np.testing.assert_array_equal(array, getattr(second, name), err_msg=name)
    assert first.active.dtype == bool and (first.outcome, first.duration) == (second.outcome, second.duration)
    box = value_function.spec.control
    assert np.all(first.applied >= box.lo - 1e-9) and np.all(first.applied <= box.hi + 1e-9)
    if filter_name in ("none", "cbf", "abs"):
        assert first.records == [] and first.delta is None
    else:
        assert len(first.records) == steps and first.delta is not None
        np.testing.assert_array_equal([r.active for r in first.records], first.active)
        assert all(np.isfinite(r.value) and r.bound.shape == (2,) for r in first.records)
        assert [r.value for r in first.records] == [r.value for r in second.records]
    if filter_name == "none":
        np.testing.assert_array_equal(first.applied, first.nominal)
    assert set(first.metrics) >= {"v_bar", "r_bar", "q_bar", "stall", "first_intervention", "deviation"}


def test_each_steps_clearance_and_speed_are_those_after_it(
    value_function: ValueFunction, grids: OracleGrids
) -> None:
    """Taken for all the steps when the episode ends, step t's clearance and speed are, bit for bit,
    the failure function at the next step's true position (the end pose after the last step) and
    the planar speed read right after step t."""
    spec = EpisodeSpec(PILLAR, planner="NVE", filter="ocr", start=START, timeout=2.0)
    episode = Episode(spec, value_function, grids)
    steps, speeds = [], []
    while len(steps) < episode.max_steps and (not steps or steps[-1].outcome is None):
        steps.append(episode.step())
        speeds.append(float(np.hypot(*episode.scene.velocity[:2])))
    result = episode_result(episode, steps)
    after = np.vstack([result.poses[1:, :2], episode.scene.pose[:2]])
    assert result.clearance.tolist() == [float(signed_distance(p, PILLAR, spec.robot_radius)) for p in after]
    assert result.speed.tolist() == speeds and max(speeds) > 0.5
    assert len(steps) > 20 and np.ptp(result.clearance) > 0.05  # the robot moved relative to the pillar


def test_the_step_function_takes_a_given_nominal_and_reports_the_scan_age(value_function) -> None:
    spec = EpisodeSpec(PILLAR, planner="PS", filter="ocr", start=START)
    episode = Episode(spec, value_function)
    assert episode.lidar.spec == value_function.spec.lidar  # the model's sensor, not the default
    command = np.array([0.7, -0.3])
    steps = [episode.step(command) for _ in range(6)]
    assert all(np.array_equal(s.nominal, command) for s in steps)  # the planner is not asked
    # a scan every 0.1 s = 5 control steps: the scan is held, and the filter sees its age
    assert [s.scan_pose.tolist() == steps[0].scan_pose.tolist() for s in steps] == [True] * 5 + [False]
    np.testing.assert_allclose([s.scan_age for s in steps], [0.0, 0.02, 0.04, 0.06, 0.08, 0.0])


def test_each_ablation_removes_one_thing(value_function) -> None:
    """OCR\\DE drops the estimator (bound zero), OCR\\C the calibration (delta zero) and keeps the
    estimator, as docs/export.md and the paper's Table III define them; OCR keeps both."""
    safety = {
        name: Episode(EpisodeSpec(PILLAR, filter=name, start=START), value_function).filter.safety
        for name in ("ocr", "ocr_no_de", "ocr_no_cal")
    }
    assert safety["ocr"].estimator is not None and safety["ocr"].delta == value_function.delta
    assert safety["ocr_no_de"].estimator is None and safety["ocr_no_de"].delta == value_function.delta
    assert safety["ocr_no_cal"].estimator is not None and safety["ocr_no_cal"].delta == 0.0
    far = EpisodeSpec(PILLAR, filter="ocr_no_cal", start=(-5.0, 0.0, 0.0), timeout=5.0)
    bounds = run_episode(far, value_function).bounds
    # once the estimator is ready: its bound, not the trained maximum (what OCR\\C had before)
    assert np.all(bounds[-10:] < np.asarray(value_function.spec.disturbance_hi))


def test_a_go1_episode_records_its_joint_trajectory_and_the_disc_none() -> None:
    """The replays' input: the Go1's qpos (trunk position, quaternion, 12 joints) at the start of
    each step, the same instant as ``poses``; the disc's pose is all of its state."""
    needs_go1("go1")
    spec = EpisodeSpec(np.zeros((0, 3)), planner="NVE", policy="go1", start=(-5.0, 0.0, 0.3), timeout=1.0)
    result = run_episode(spec)
    episode = Episode(spec)
    assert result.qpos.shape == (50, episode.scene.model.nq) == (50, 19)
    np.testing.assert_array_equal(result.qpos[0], episode.scene.data.qpos)  # the standing start
    np.testing.assert_array_equal(result.qpos[:, :2], result.poses[:, :2])
    w, z = result.qpos[:, 3], result.qpos[:, 6]
    np.testing.assert_allclose(np.linalg.norm(result.qpos[:, 3:7], axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (2 * np.arctan2(z, w) - result.poses[:, 2]))), 0.0, atol=0.02
    )
    assert 0.2 < result.qpos[:, 2].min() and result.qpos[:, 2].max() < 0.35  # the trunk's height (m)
    joints = result.qpos[:, 7:]
    # the trot swings every hip and knee: each joint's range over 1 s, in rad
    assert (np.ptp(joints.reshape(50, 4, 3)[:, :, 1:], axis=0) > 0.1).all(), np.ptp(joints, axis=0)
    disc = run_episode(EpisodeSpec(np.zeros((0, 3)), planner="NVE", policy="agile", timeout=0.2))
    assert disc.qpos is None


def test_the_result_fields_are_documented() -> None:
    documented = EpisodeResult.__doc__
    for field in fields(EpisodeResult):
        assert f"{field.name}:" in documented, field.name


@pytest.mark.parametrize("objective", list(OBJECTIVES))
def test_the_objective_reaches_the_runtime_filter_of_ocr_and_the_oracle(
    value_function, objective: str
) -> None:
    for name in ("ocr", "oracle", "oracle_fixed"):
        spec = EpisodeSpec(PILLAR, planner="NVE", filter=name, start=START, objective=objective)
        assert Episode(spec, value_function).filter.safety.objective.name == objective
    with pytest.raises(ValueError, match=r"filter objective 'lively' not found; available: \('paper'"):
        EpisodeSpec(PILLAR, objective="lively")


def test_the_configured_objective_reaches_every_benchmark_episode(compose_config) -> None:
    settings = BenchmarkSpec.from_config(compose_config("sim", ["experiment=smoke", "filter.objective=turn"]))
    condition = trial_condition(settings.seed, "hard", 0)
    assert {spec.objective for spec in settings.episodes(condition, 0)} == {"turn"}
    cfg = compose_config("episode", ["filter.objective=weighted", "filter.name=oracle", "filter.delta=0.5"])
    spec = episode_from_config(cfg)
    assert (spec.objective, spec.filter, spec.delta) == ("weighted", "oracle", 0.5)


def test_the_go1_plans_and_filters_within_the_box_it_tracks() -> None:
    needs_go1("go1")
    spec = EpisodeSpec(PILLAR, planner="NVE", policy="go1", filter="oracle_fixed", start=START, timeout=1.0)
    episode = Episode(spec)
    assert episode.deployment.control == ControlBox(v=(0.0, 1.0), w=(-2.0, 2.0))
    # the oracle's value is the model's problem (the network's box), as OCR's is, not the robot's box
    assert episode.filter.exact.spec.control == ControlBox() != episode.deployment.control
    result = run_episode(spec, grids=OracleGrids())
    assert result.nominal[:, 0].max() <= 1.0 and result.applied[:, 0].max() <= 1.0 + 1e-9


def test_nve_head_on_at_a_pillar_stays_clear_and_the_tie_break_reaches_the_goal(grids: OracleGrids) -> None:
    """One pillar on the line from start to goal: where the filter first acts dV/dtheta = 0, so the
    ``paper`` objective brakes the robot to (almost) a stop, and whether it then turns aside rests on
    which way round-off tips a symmetric standstill: only that it never touches is asserted. The
    ``turn`` objective's tie-break turns at once and reaches the goal."""
    for objective in ("paper", "turn"):
        spec = EpisodeSpec(
            np.array([[0.0, 0.0, 0.8]]), planner="NVE", filter="oracle", objective=objective, timeout=30.0
        )
        result = run_episode(spec, None, grids)
        assert result.outcome != "collision" and result.clearance.min() > 0, objective
        assert result.active.any()  # the filter acted
        if objective == "turn":
            assert result.outcome == "success"


@pytest.mark.slow
def test_the_go1_walks_into_an_obstacle_on_its_path_and_the_oracle_stops_it(grids: OracleGrids) -> None:
    needs_go1("go1")
    outcomes = {}
    for name in ("none", "oracle"):
        spec = EpisodeSpec(
            np.array([[-2.0, 0.0, 0.5]]), planner="NVE", policy="go1", filter=name, start=(-4.5, 0.0, 0.0),
            timeout=6.0,
        )  # fmt: skip
        result = run_episode(spec, grids=grids)
        outcomes[name] = result.outcome
        if name == "oracle":
            assert result.clearance.min() > 0.3  # it slowed and turned well before the obstacle
    # the oracle may stop in front of the obstacle or get round it: only that it never touches it
    assert outcomes["none"] == "collision" and outcomes["oracle"] != "collision", outcomes
