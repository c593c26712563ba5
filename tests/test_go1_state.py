"""The Go1's state estimate from its IMU and legs (issue 22): exact with perfect sensors, close to
the truth with the default ones, drifting in yaw as a gyro's bias says, and what the planner and
the filter read."""

from __future__ import annotations

import dataclasses
import importlib.util
import math

import numpy as np
import pytest

from sim.episode import Episode
from sim.robots import policy_kind
from sim.robots.go1 import model as go1
from sim.robots.go1.state import PERFECT_SENSORS, EstimatedState, SensorSpec, TrueState
from sim.robots.go1.trot import TROT, Go1Controller
from sim.types import EpisodeSpec

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("mujoco_playground") is None,
    reason=f"the Go1 model is not installed: {go1.INSTALL}",
)

CONTROL_PERIOD = 0.02  # s


def trotting(sensors: SensorSpec | None, friction: float = 0.5, payload: float = 1.0) -> Go1Controller:
    """A trot controller on an empty floor, standing at the origin."""
    kind = policy_kind("go1")
    spec = EpisodeSpec(np.zeros((0, 3)), payload=payload, friction=friction, policy="go1", start=(0, 0, 0.3))
    scene = kind.build_scene(kind.arena(spec))
    return Go1Controller(scene, CONTROL_PERIOD, TROT, sensors)


def random_twists(seconds: float, seed: int = 0):
    """A twist of the go1 box, changed every second, for each control period of ``seconds``."""
    rng = np.random.default_rng(seed)
    for k in range(round(seconds / CONTROL_PERIOD)):
        if k % 50 == 0:
            twist = np.array([rng.uniform(0.0, 1.0), rng.uniform(-2.0, 2.0)])
        yield twist


def record_errors(controller: Go1Controller) -> list[np.ndarray]:
    """Wraps the estimate's ``read`` so that each physics step appends (estimate - truth) of
    (x, y, z, vx, vy, vz, the trunk's up axis in the world (3,), yaw) to the returned list."""
    estimate, errors = controller.state, []
    truth = TrueState(estimate.scene, estimate.jacobians[:12])
    read = estimate.read

    def read_and_compare(stance):
        mine, true = read(stance), truth.read(stance)
        up = np.array(mine.rot[6:9]) - np.array(true.rot[6:9])
        yaw = math.remainder(mine.yaw - true.yaw, math.tau)
        errors.append(np.r_[np.subtract(mine.pos, true.pos), np.subtract(mine.vel, true.vel), up, yaw])
        return mine

    estimate.read = read_and_compare
    return errors


def test_with_perfect_sensors_and_no_corrections_the_estimate_is_the_truth() -> None:
    """Noiseless sensors integrated as MuJoCo's step integrates: every quantity the trot reads
    equals the truth at every physics step (the frame changes, the feet, their velocities)."""
    controller = trotting(PERFECT_SENSORS)
    estimate = controller.state
    truth = TrueState(estimate.scene, estimate.jacobians[:12])
    read, worst = estimate.read, {}

    def read_and_compare(stance):
        mine, true = read(stance), truth.read(stance)
        for name in ("rot", "pos", "vel", "omega", "com", "foot_velocities", "to_world", "joint_velocities"):
            worst[name] = max(
                worst.get(name, 0.0),
                float(np.max(np.abs(np.subtract(getattr(mine, name), getattr(true, name))))),
            )
        worst["feet"] = max(worst.get("feet", 0.0), float(np.max(np.abs(np.subtract(mine.feet, true.feet)))))
        return mine

    estimate.read = read_and_compare
    for twist in random_twists(3.0):
        controller.step(twist)
    assert set(worst) == {
        "rot",
        "pos",
        "vel",
        "omega",
        "com",
        "foot_velocities",
        "to_world",
        "joint_velocities",
        "feet",
    }
    assert max(worst.values()) < 1e-9, worst
    assert np.hypot(*controller.scene.pose[:2]) > 0.3  # it walked


def test_the_default_sensors_keep_the_estimate_near_the_truth_over_thirty_seconds_of_random_twists() -> None:
    controller = trotting(SensorSpec())
    errors = record_errors(controller)
    for twist in random_twists(30.0):
        controller.step(twist)
        assert not controller.scene.fallen()
    e = np.array(errors)
    rms = np.sqrt(np.mean(e**2, axis=0))
    assert rms[3] < 0.06 and rms[4] < 0.06, rms[3:5]  # m/s, horizontal velocity
    assert rms[6] < 0.015 and rms[7] < 0.015, rms[6:8]  # the up axis' tilt, rad
    assert np.max(np.abs(e[:, 2])) < 0.02  # m, height
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 0.5  # m, dead reckoning over about 15 m
    assert np.max(np.abs(e[:, 9])) < 0.1  # rad, yaw (gyro bias 0.001 rad/s)
    assert np.max(np.abs(e[:, 3:5])) > 1e-3  # the sensors' errors reach the estimate


def test_yaw_drifts_with_the_gyro_bias_while_the_tilt_correction_bounds_roll_and_pitch() -> None:
    """Standing for 5 s with a biased gyro (0.005 rad/s per axis, five times the default) and
    otherwise noiseless sensors: the yaw error is the bias times the time (no magnetometer);
    without the accelerometer's correction the tilt error grows as the bias does, with it it stays
    near bias / gain."""
    seconds, final = 5.0, {}
    quiet = dataclasses.replace(
        SensorSpec(), gyro_noise=0.0, gyro_bias=0.005, accel_noise=0.0, accel_bias=0.0,
        joint_noise=0.0, joint_velocity_noise=0.0,
    )  # fmt: skip
    for gain in (0.0, 1.0):
        controller = trotting(dataclasses.replace(quiet, tilt_gain=gain))
        errors = record_errors(controller)
        for _ in range(round(seconds / CONTROL_PERIOD)):
            controller.step(np.zeros(2))
        assert not controller.scene.fallen()
        final[gain] = (np.array(errors[-1]), controller.state.gyro_bias)
    for gain, (error, bias) in final.items():
        assert error[9] == pytest.approx(bias[2] * seconds, rel=0.1), gain
    (drift, bias), (corrected, _) = final[0.0], final[1.0]
    tilt_bias = float(np.hypot(bias[0], bias[1]))
    assert tilt_bias > 1e-3  # the draw gave the test something to measure
    assert np.linalg.norm(drift[6:9]) == pytest.approx(tilt_bias * seconds, rel=0.15)
    assert np.linalg.norm(corrected[6:9]) < 1.5 * tilt_bias / 1.0


def test_the_planner_and_the_filter_read_the_robots_estimate() -> None:
    spec = EpisodeSpec(np.zeros((0, 3)), policy="go1", planner="NVE", filter="none", start=(0, 0, 0))
    episode = Episode(spec)
    for _ in range(100):
        episode.step()
    _, observation = episode.observe()
    estimate = episode.controller.pose_estimate
    np.testing.assert_array_equal(observation.pose, estimate)
    offset = np.hypot(*(estimate[:2] - episode.scene.pose[:2]))
    assert 0.0 < offset < 0.1  # m, after 2 s


def test_the_true_state_policy_and_the_disc_give_the_true_pose() -> None:
    for policy in ("go1_true_state", "agile"):
        episode = Episode(EpisodeSpec(np.zeros((0, 3)), policy=policy, planner="NVE", filter="none"))
        for _ in range(20):
            episode.step()
        assert episode.controller.pose_estimate is None
        _, observation = episode.observe()
        np.testing.assert_array_equal(observation.pose, episode.scene.pose)


def test_bad_sensor_values_are_named() -> None:
    with pytest.raises(ValueError, match="gyro_noise"):
        SensorSpec(gyro_noise=-0.1)
    with pytest.raises(ValueError, match="tilt_gain"):
        SensorSpec(tilt_gain=float("nan"))


def test_every_episode_of_a_scene_draws_the_same_sensor_errors() -> None:
    a, b = trotting(SensorSpec()), trotting(SensorSpec())
    c = trotting(SensorSpec(seed=1))
    assert isinstance(a.state, EstimatedState)
    np.testing.assert_array_equal(a.state.gyro_bias, b.state.gyro_bias)
    assert not np.array_equal(a.state.gyro_bias, c.state.gyro_bias)
