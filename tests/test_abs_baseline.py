"""The ABS baseline: its features, the trainer at a smoke size, the exported policy as a planner and
the reach-avoid filter's switch and search, on the real MuJoCo episodes and ONNX Runtime."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from ocr_vn.spec import ControlBox
from sim.abs_baseline.features import (
    FEATURES,
    SECTORS,
    TwistEstimate,
    action_of_twist,
    observation,
    twist_of_action,
)
from sim.benchmark.conditions import trial_condition
from sim.types import EpisodeSpec, Observation


@pytest.fixture(scope="module")
def trained(tmp_path_factory, compose_config) -> Path:
    """The trainer's three stages at the smoke size, into a fresh folder."""
    from sim.abs_baseline.train import run

    folder = tmp_path_factory.mktemp("abs")
    cfg = compose_config("abs", ["experiment=smoke", f"abs.output_dir={folder}"])
    summary = run(OmegaConf.to_container(cfg.abs, resolve=True))
    assert summary["policy"]["timesteps"] >= 256 and summary["reach_avoid"]["samples"] > 0
    return folder


def test_the_twist_estimate_is_the_pose_difference_in_the_robot_frame() -> None:
    estimate = TwistEstimate(0.02)
    assert np.all(estimate.update(np.array([1.0, 2.0, 0.5])) == 0.0)
    moved = np.array([1.0 + 0.03 * math.cos(0.5), 2.0 + 0.03 * math.sin(0.5), 0.5 + 0.02])
    np.testing.assert_allclose(estimate.update(moved), [1.5, 1.0], atol=1e-9)


def test_the_observation_reads_the_nearest_ray_of_each_sector_and_the_goal_in_the_robot_frame() -> None:
    scan = np.full(100, 10.0)
    scan[50] = 1.0  # straight ahead: rays start behind the robot
    features = observation(np.array([0.0, 0.0, math.pi / 2]), scan, np.array([-3.0, 0.0]), np.zeros(2))
    assert features.shape == (FEATURES,) and features.dtype == np.float32
    assert features[SECTORS // 2] == pytest.approx(0.25) and np.sum(features[:SECTORS] < 1) == 1
    # the goal lies to the robot's left: bearing +pi/2
    np.testing.assert_allclose(features[SECTORS : SECTORS + 3], [0.3, 0.0, 1.0], atol=1e-6)
    with pytest.raises(ValueError, match="99 rays"):
        observation(np.zeros(3), np.ones(99), np.ones(2), np.zeros(2))


def test_actions_map_onto_the_training_box_and_back() -> None:
    np.testing.assert_allclose(
        twist_of_action(np.array([[-1, -1], [1, 1], [0, 0]])), [[0, -2], [2, 2], [1, 0]]
    )
    twists = np.array([[0.3, -1.2], [1.9, 0.4]])
    np.testing.assert_allclose(twist_of_action(action_of_twist(twists)), twists)
    np.testing.assert_allclose(twist_of_action(np.array([5.0, -5.0])), [2.0, -2.0])


def test_the_trainer_writes_both_networks_its_curve_and_refuses_other_settings(
    trained: Path, compose_config
) -> None:
    from sim.abs_baseline.train import run

    assert {"agile.onnx", "reach_avoid.onnx", "curves.csv", "summary.json", "settings.json"} <= {
        p.name for p in trained.iterdir()
    }
    assert len((trained / "curves.csv").read_text().splitlines()) >= 2
    cfg = compose_config("abs", ["experiment=smoke", f"abs.output_dir={trained}", "abs.seed=5"])
    with pytest.raises(ValueError, match="other settings"):
        run(OmegaConf.to_container(cfg.abs, resolve=True))
    # the reach-avoid stage's own settings refit it alone: the policy's file is kept
    policy = (trained / "agile.onnx").stat().st_mtime_ns
    cfg = compose_config(
        "abs", ["experiment=smoke", f"abs.output_dir={trained}", "abs.reach_avoid.gamma=0.8"]
    )
    run(OmegaConf.to_container(cfg.abs, resolve=True))
    assert (trained / "agile.onnx").stat().st_mtime_ns == policy and (trained / "reach_avoid.onnx").is_file()


@pytest.mark.parametrize(
    ("override", "message"),
    [("abs.envs=0", "abs.envs must be an integer >= 1"), ("abs.reach_avoid.gamma=1.0", "a discount in")],
)
def test_the_trainer_refuses_a_setting_out_of_range_before_any_work(
    override: str, message: str, compose_config, tmp_path: Path
) -> None:
    from sim.abs_baseline.train import run

    cfg = compose_config("abs", ["experiment=smoke", f"abs.output_dir={tmp_path / 'abs'}", override])
    with pytest.raises(ValueError, match=message):
        run(OmegaConf.to_container(cfg.abs, resolve=True))
    assert not (tmp_path / "abs").exists()


def _seen(pose: np.ndarray, scan: np.ndarray) -> Observation:
    return Observation(np.zeros(3), scan, 0.0, pose, None)


def test_the_filter_passes_above_its_threshold_and_recovers_inside_the_box_below(trained: Path) -> None:
    from sim.abs_baseline.runtime import ReachAvoidFilter

    box, goal = ControlBox(), np.array([5.0, 0.0])
    scan = np.random.default_rng(0).uniform(0.5, 10.0, 100)
    pose, nominal = np.array([-1.0, 0.2, 0.1]), np.array([1.5, -0.5])
    never = ReachAvoidFilter(trained, goal, box, 0.02, -np.inf, 10, 0.2)
    decision = never(nominal, _seen(pose, scan))
    assert not decision.active and np.array_equal(decision.twist, nominal)
    always = ReachAvoidFilter(trained, goal, box, 0.02, np.inf, 10, 0.2)
    decision = always(nominal, _seen(pose, scan))
    assert (
        decision.active
        and np.all(decision.twist >= box.lo - 1e-9)
        and np.all(decision.twist <= box.hi + 1e-9)
    )
    # the search climbs the value from the nominal: it never ends lower than it started
    features = observation(pose, scan, goal, np.zeros(2))
    start, end = always.value(features, action_of_twist(np.stack([nominal, decision.twist])))
    # a robot that tracks a smaller box gets its recovery clipped into it
    slow = ControlBox(v=(0.0, 1.0), w=(-1.0, 1.0))
    clipped = ReachAvoidFilter(trained, goal, slow, 0.02, np.inf, 10, 0.2)(nominal, _seen(pose, scan)).twist
    assert np.all(clipped >= slow.lo) and np.all(clipped <= slow.hi)
    assert end >= start


def test_abs_agile_drives_a_benchmark_episode_and_every_filter_wraps_it(
    trained: Path, smoke_model: Path
) -> None:
    from ocr_vn.runtime import ValueFunction
    from sim.episode import run_episode

    condition = trial_condition(0, "easy", 0)
    value_function = ValueFunction.load(smoke_model, batch_invariant=True)
    for name in ("none", "abs", "ocr"):
        spec = EpisodeSpec(
            **condition.episode_fields(), planner="ABS", filter=name, timeout=2.0, abs_dir=str(trained)
        )
        result = run_episode(spec, value_function)
        assert len(result.applied) > 10
        box = value_function.spec.control
        assert np.all(result.applied >= box.lo - 1e-9) and np.all(result.applied <= box.hi + 1e-9)
        # the policy decides once per scan: its twist changes only at scan steps
        changes = np.flatnonzero(np.any(np.diff(result.nominal, axis=0) != 0, axis=1)) + 1
        assert np.all(changes % 5 == 0)


def test_abs_refuses_to_build_without_its_folder() -> None:
    from sim.episode import Episode

    condition = trial_condition(0, "easy", 0)
    with pytest.raises(ValueError, match="planner 'ABS' needs the trained ABS folder"):
        Episode(EpisodeSpec(**condition.episode_fields(), planner="ABS"))
    with pytest.raises(ValueError, match="filter 'abs' needs the trained ABS folder"):
        Episode(EpisodeSpec(**condition.episode_fields(), filter="abs"))


def test_the_first_block_and_the_grid_compose(compose_config) -> None:
    from sim.benchmark.conditions import GRID_CELLS
    from sim.benchmark.spec import BenchmarkSpec

    block = BenchmarkSpec.from_config(compose_config("sim", ["experiment=abs"]))
    assert block.planners == ("ABS",) and "abs" in block.filters and block.output_dir.endswith("sim_abs")
    assert "abs_sha256" in block.stored() and "abs_threshold" in block.stored()["filter_settings"]
    grid = BenchmarkSpec.from_config(compose_config("sim", ["sim=abs_grid"]))
    assert grid.difficulties == tuple(GRID_CELLS) and grid.family == "dynamics"
    cell = trial_condition(0, "payload-0.5_friction0.75", 3, "dynamics")
    medium = trial_condition(0, "medium", 3)
    assert (cell.payload, cell.friction) == (-0.5, 0.75) and np.array_equal(cell.obstacles, medium.obstacles)
    # folders without ABS keep the settings they stored before it
    table = BenchmarkSpec.from_config(compose_config("sim", []))
    assert "abs_sha256" not in table.stored() and "abs_threshold" not in table.stored()["filter_settings"]


def test_the_reach_avoid_value_never_exceeds_the_clearance_and_a_collision_ends_below_zero() -> None:
    from sim.abs_baseline.train import reach_avoid_labels

    clearance = np.array([2.0, 0.8, 0.4, 0.6, 0.05])
    crashed = reach_avoid_labels(clearance, "collision", gamma=0.9, cap=1.0)
    assert crashed[-1] == 0.0 and np.all(crashed <= np.minimum(clearance, 1.0) + 1e-12)
    reached = reach_avoid_labels(clearance, "success", gamma=0.9, cap=1.0)
    assert reached[-1] == pytest.approx(0.05) and np.all(crashed <= reached)
    # a dip ahead lowers the value of every decision before it, the nearer the more
    assert reached[2] < reached[1] < 1.0 and reached[0] > reached[1]
