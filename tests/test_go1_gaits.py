"""The Go1's two registered trots: each walks and turns at the top of its own box on the
benchmark's hardest floor, the boxes lie in the model's, and the slow trot answers a step later."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from ocr_vn.spec import ControlBox
from sim.benchmark.conditions import DIFFICULTIES
from sim.episode import Episode
from sim.robots import POLICIES, policy_kind
from sim.robots.go1 import model as go1
from sim.robots.go1.trot import SLOW_TROT, TROT, tracked_box
from sim.types import EpisodeSpec, LowLevelPolicy, Scene

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("mujoco_playground") is None,
    reason=f"the Go1 model is not installed: {go1.INSTALL}",
)

LEGGED = ("go1", "go1_slow")  # both on their IMU and leg-kinematics state estimate
CONTROL_PERIOD = 0.02  # s
# the benchmark's hardest floor for a trot: its lowest friction under its highest payload
LOWEST_FRICTION = min(x for d in DIFFICULTIES.values() for interval in d["friction"] for x in interval)
HIGHEST_PAYLOAD = max(x for d in DIFFICULTIES.values() for interval in d["payload"] for x in interval)


def on_the_hardest_floor(policy: str) -> tuple[Scene, LowLevelPolicy]:
    """``policy``'s scene (empty, standing at the origin) and controller on the hardest floor."""
    kind = policy_kind(policy)
    spec = EpisodeSpec(
        np.zeros((0, 3)), payload=HIGHEST_PAYLOAD, friction=LOWEST_FRICTION, policy=policy, start=(0, 0, 0)
    )
    scene = kind.build_scene(kind.arena(spec))
    return scene, kind.make_controller(scene, CONTROL_PERIOD)


def step_response(policy: str, twist: tuple[float, float], seconds: float) -> np.ndarray:
    """(T, 2) achieved (v m/s along the heading, yaw rate rad/s) per control period after a step to
    ``twist`` from standing, on the hardest floor; asserts the robot never falls."""
    scene, controller = on_the_hardest_floor(policy)
    achieved = []
    for _ in range(round(seconds / CONTROL_PERIOD)):
        controller.step(np.asarray(twist, dtype=float))
        assert not scene.fallen(), (policy, twist, scene.data.qpos[:7])
        vx, vy, w = scene.velocity
        yaw = scene.pose[2]
        achieved.append((vx * math.cos(yaw) + vy * math.sin(yaw), w))
    return np.array(achieved)


def test_the_registry_lists_both_trots_with_the_boxes_of_their_gaits() -> None:
    assert set(LEGGED) <= set(POLICIES)
    assert policy_kind("go1").box == tracked_box(TROT) == ControlBox(v=(0.0, 1.0), w=(-2.0, 2.0))
    assert policy_kind("go1_slow").box == tracked_box(SLOW_TROT) == ControlBox(v=(0.0, 0.8), w=(-1.5, 1.5))
    for name in LEGGED:
        assert ControlBox().contains(policy_kind(name).box), name  # the model's (the contract's) box
        assert policy_kind(name).articulated, name  # its episodes record the legs for the video and log


def test_an_episode_plans_and_filters_within_the_slow_trots_box() -> None:
    spec = EpisodeSpec(np.array([[0.0, 0.0, 0.5]]), planner="NVE", policy="go1_slow", filter="oracle_fixed")
    episode = Episode(spec)
    assert episode.deployment.control == policy_kind("go1_slow").box
    assert episode.controller.gait == SLOW_TROT


@pytest.mark.parametrize("policy", [*LEGGED, "go1_true_state"])
@pytest.mark.parametrize("corner", ["forward", "in place", "arc"])
def test_tracks_the_top_of_its_box_on_the_hardest_floor(policy: str, corner: str) -> None:
    box = policy_kind(policy).box
    twist = {"forward": (box.v[1], 0.0), "in place": (0.0, box.w[1]), "arc": (box.v[1], box.w[1])}[corner]
    steady = step_response(policy, twist, 3.0)[-50:].mean(axis=0)  # the last second
    # on its state estimate the trot runs up to 0.053 m/s slow in the (1 m/s, 2 rad/s) arc here: the
    # stance feet creep outwards in a hard turn and the leg odometry reads the creep as speed
    # (sim.robots.go1.state; on the true state, go1_true_state, 0.006)
    tolerance = (0.07, 0.05) if corner == "arc" and policy != "go1_true_state" else (0.05, 0.05)
    np.testing.assert_allclose(steady[0], twist[0], atol=tolerance[0])
    np.testing.assert_allclose(steady[1], twist[1], atol=tolerance[1])


def test_commands_past_the_slow_box_are_clipped_to_it() -> None:
    steady = step_response("go1_slow", (2.0, -2.0), 3.0)[-50:].mean(axis=0)
    np.testing.assert_allclose(steady, (0.8, -1.5), atol=0.05)


def test_the_slow_trot_answers_a_step_later() -> None:
    """Over the first half second after the same step from standing, the slow trot (0.4x the rate
    limits) covers well under the default's distance and turn: the two characters differ."""
    for k, twist in enumerate(((0.8, 0.0), (0.0, 1.5))):
        fast, slow = (step_response(p, twist, 0.5)[:, k].mean() for p in LEGGED)
        assert slow < 0.7 * fast, (twist, fast, slow)
        assert fast > 0.3 * twist[k], (twist, fast)  # the default trot is on its way


def test_the_slow_trot_does_not_fall_in_a_minute_of_random_twists_on_the_hardest_floor() -> None:
    """A random twist of its box (15 % of them a stop) held for 1 s at a time, 60 times."""
    box, rng = policy_kind("go1_slow").box, np.random.default_rng(3)
    scene, controller = on_the_hardest_floor("go1_slow")
    walked, last = 0.0, scene.pose[:2]
    for _ in range(60):
        twist = np.array([rng.uniform(*box.v), rng.uniform(*box.w)]) if rng.random() > 0.15 else np.zeros(2)
        for _ in range(round(1.0 / CONTROL_PERIOD)):
            controller.step(twist)
            assert not scene.fallen(), (twist, scene.data.qpos[:7])
            walked, last = walked + float(np.hypot(*(scene.pose[:2] - last))), scene.pose[:2]
    assert walked > 15.0, walked  # m: it walked (the mean command is about 0.35 m/s)
