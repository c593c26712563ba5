"""The Go1's state estimate from its IMU and legs: exact with perfect sensors, close to
the truth with the default ones, drifting in yaw as a gyro's bias says, and what the planner and
the filter read."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import subprocess
import sys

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
# m/s RMS (forward, lateral): 0.012 and 0.021 here; without the feet's rolling 0.030 and 0.030, with
# it the wrong way round 0.056 and 0.042
LIMIT_ODOMETRY = (0.02, 0.03)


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
    (x, y, z (m), the body-frame velocity (3,) m/s, the world's up axis in the trunk frame (3,),
    yaw rad) to the returned list."""
    estimate, errors = controller.state, []
    truth = TrueState(estimate.scene, estimate.jacobians[:12])
    read = estimate.read

    def body_velocity(state) -> np.ndarray:
        return np.array(state.vel) @ np.array(state.rot).reshape(3, 3)

    def read_and_compare(stance):
        mine, true = read(stance), truth.read(stance)
        up = np.array(mine.rot[6:9]) - np.array(true.rot[6:9])
        yaw = math.remainder(mine.yaw - true.yaw, math.tau)
        velocity = body_velocity(mine) - body_velocity(true)
        errors.append(np.r_[np.subtract(mine.pos, true.pos), velocity, up, yaw])
        return mine

    estimate.read = read_and_compare
    return errors


def test_with_perfect_sensors_and_no_corrections_the_estimate_is_the_truth_seen_from_its_frame() -> None:
    """Noiseless sensors integrated as MuJoCo's step integrates, the estimate started in a frame
    0.3 rad and (0.5, -0.2) m off the world's: every quantity the trot reads is the truth carried
    into that frame, at every physics step (the frame changes, the feet, their velocities)."""
    controller = trotting(PERFECT_SENSORS)
    estimate = controller.state
    estimate.frame = (0.5, -0.2, 0.3)
    controller.reset()
    truth = TrueState(estimate.scene, estimate.jacobians[:12])
    c, s = math.cos(0.3), math.sin(0.3)
    turn, shift = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([0.5, -0.2, 0.0])
    read, worst = estimate.read, {}

    def read_and_compare(stance):
        mine, true = read(stance), truth.read(stance)
        expected = {
            "rot": turn @ np.reshape(true.rot, (3, 3)),
            "pos": turn @ true.pos + shift,
            "vel": turn @ true.vel,
            "omega": true.omega,
            "feet": np.array(true.feet) @ turn.T + shift,
            "com": turn @ true.com + shift,
            "foot_velocities": np.reshape(true.foot_velocities, (4, 3)) @ turn.T,
            "to_world": turn.T,
            "joint_velocities": true.joint_velocities,
        }
        for name, value in expected.items():
            error = float(np.max(np.abs(np.reshape(getattr(mine, name), np.shape(value)) - value)))
            worst[name] = max(worst.get(name, 0.0), error)
        return mine

    estimate.read = read_and_compare
    for twist in random_twists(3.0):
        controller.step(twist)
    assert len(worst) == 9 and max(worst.values()) < 1e-9, worst
    assert np.hypot(*controller.scene.pose[:2]) > 0.3  # it walked
    assert abs(math.remainder(controller.pose_estimate[2] - controller.scene.pose[2] - 0.3, math.tau)) < 1e-2


def test_the_default_sensors_keep_the_estimate_near_the_truth_over_thirty_seconds_of_random_twists() -> None:
    controller = trotting(SensorSpec())
    errors = record_errors(controller)
    for twist in random_twists(30.0):
        controller.step(twist)
        assert not controller.scene.fallen()
    e = np.array(errors)
    rms = np.sqrt(np.mean(e**2, axis=0))
    # measured 0.014 / 0.029 m/s, 0.0075 / 0.0066, 0.006 m and 0.13 m (the rolling taken the wrong
    # way: 0.065 / 0.060 m/s and 0.44 m)
    assert rms[3] < 0.045 and rms[4] < 0.045, rms[3:5]  # m/s, body-frame horizontal velocity
    assert rms[6] < 0.012 and rms[7] < 0.012, rms[6:8]  # the up axis' tilt components
    assert np.max(np.abs(e[:, 2])) < 0.02  # m, height
    assert np.max(np.hypot(e[:, 0], e[:, 1])) < 0.3  # m, dead reckoning over about 15 m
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


def test_every_episode_of_a_scene_draws_the_same_sensor_errors_in_any_process() -> None:
    """The biases and the noise come from the scene's description and the seed alone: a reset, a
    second controller and another process draw the same, another seed does not."""
    a, b, c = trotting(SensorSpec()), trotting(SensorSpec()), trotting(SensorSpec(seed=1))
    assert isinstance(a.state, EstimatedState)
    first = (a.state.gyro_bias.copy(), a.state._draw()[1].copy())
    a.reset()
    for other in (a, b):
        np.testing.assert_array_equal(other.state.gyro_bias, first[0])
        np.testing.assert_array_equal(other.state._draw()[1], first[1])
    assert not np.array_equal(c.state.gyro_bias, first[0])
    script = (
        "import sys; sys.path.insert(0, 'tests'); import test_go1_state as t; "
        "s = t.trotting(t.SensorSpec()).state; print(repr(s.gyro_bias.tolist()))"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    assert eval(out) == first[0].tolist()


def test_leg_odometry_alone_tracks_the_body_velocity() -> None:
    """Noiseless sensors, the corrections on: over 10 s of random twists the body-frame velocity
    error stays small (a foot's rolling or the odometry's sign taken the wrong way doubles it)."""
    quiet = dataclasses.replace(
        SensorSpec(), gyro_noise=0.0, gyro_bias=0.0, accel_noise=0.0, accel_bias=0.0,
        joint_noise=0.0, joint_velocity_noise=0.0,
    )  # fmt: skip
    controller = trotting(quiet)
    errors = record_errors(controller)
    for twist in random_twists(10.0, seed=1):
        controller.step(twist)
    rms = np.sqrt(np.mean(np.array(errors)[:, 3:5] ** 2, axis=0))
    assert np.all(rms < np.array(LIMIT_ODOMETRY)), rms
