"""The walking Go1: the scene, its contacts and LiDAR, and the trot controller's tracking."""

from __future__ import annotations

import importlib.util

import mujoco
import numpy as np
import pytest

from data.geometry import LidarSpec, render_scan
from sim.arena import SceneSpec
from sim.lidar import MujocoLidar
from sim.robots.go1 import model as go1
from sim.robots.go1.model import Go1Scene
from sim.robots.go1.trot import Go1Controller

# located, never imported (importing it needs jax, brax and flax)
pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("mujoco_playground") is None,
    reason=f"the Go1 model is not installed: {go1.INSTALL}",
)

NO_OBSTACLES = np.zeros((0, 3))


def scene(obstacles: np.ndarray = NO_OBSTACLES, **kwargs) -> Go1Scene:
    kwargs.setdefault("start", (0.0, 0.0, 0.0))
    return Go1Scene.build(SceneSpec(obstacles, obstacle_height=go1.OBSTACLE_HEIGHT, **kwargs))


def drive(controller: Go1Controller, twist, seconds: float) -> None:
    for _ in range(round(seconds / controller.control_period)):
        controller.step(np.asarray(twist, dtype=float))
        assert not controller.scene.fallen(), controller.scene.data.qpos[:7]


def test_model_is_the_go1_with_torque_motors() -> None:
    s = scene()
    assert s.model.nu == 12 and s.model.nv == 18
    assert mujoco.mj_getTotalmass(s.model) == pytest.approx(12.74, abs=0.01)
    assert s.model.body_mass[s.robot_body] == pytest.approx(5.204)
    np.testing.assert_array_equal(s.model.actuator_biastype, mujoco.mjtBias.mjBIAS_NONE)
    np.testing.assert_allclose(s.model.actuator_ctrlrange[:, 1], [23.7, 23.7, 35.55] * 4)
    assert not np.any(s.model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    assert s.data.qpos[2] == pytest.approx(0.288, abs=0.01)


def test_missing_playground_names_the_install_command(monkeypatch) -> None:
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ModuleNotFoundError, match="pip install --no-deps playground==0.2.0"):
        go1.go1_xml_path()


def test_bad_values_are_named() -> None:
    with pytest.raises(ValueError, match="-6.0"):
        scene(payload=-6.0)
    with pytest.raises(ValueError, match="friction must be positive, got 0.0"):
        scene(friction=0.0)
    with pytest.raises(ValueError, match="twist must be finite"):
        Go1Controller(scene(), 0.02).step(np.array([np.nan, 0.0]))


def test_start_pose_friction_and_walls() -> None:
    s = scene(start=(1.0, -2.0, 3.0), friction=0.7, walls=4.0)
    np.testing.assert_allclose(s.pose, [1.0, -2.0, 3.0], atol=1e-9)
    assert s.model.geom_friction[s.foot_geoms, 0] == pytest.approx(0.7)
    floor = mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert s.model.geom_friction[floor, 0] == pytest.approx(0.7)
    assert len(s.obstacle_geoms) == 4 and not s.in_collision() and not s.fallen()


def test_fall_is_detected_by_height_and_tilt() -> None:
    s = scene()
    assert not s.fallen() and s.lidar_height == pytest.approx(s.data.qpos[2] + go1.LIDAR_MOUNT_Z)
    s.data.qpos[3:7] = (np.cos(0.5), np.sin(0.5), 0.0, 0.0)  # rolled by 1 rad
    mujoco.mj_forward(s.model, s.data)
    assert s.tilt == pytest.approx(1.0) and s.fallen()
    s.reset()
    s.data.qpos[2] = go1.FALL_HEIGHT - 0.01
    mujoco.mj_forward(s.model, s.data)
    assert s.fallen()


def test_motors_lose_torque_towards_their_rated_speed() -> None:
    s = scene()
    s.data.qvel[6:18] = 0.5 * go1.SPEED_LIMITS
    lo, hi = s.torque_bounds()
    np.testing.assert_allclose(hi, 0.5 * go1.TORQUE_LIMITS)  # driving
    np.testing.assert_allclose(lo, -go1.TORQUE_LIMITS)  # braking
    s.apply_torques(np.full(12, 100.0))
    np.testing.assert_allclose(s.data.ctrl, 0.5 * go1.TORQUE_LIMITS)


def test_payload_takes_effect() -> None:
    light, heavy = scene(payload=-1.0), scene(payload=1.0)
    assert mujoco.mj_getTotalmass(heavy.model) - mujoco.mj_getTotalmass(light.model) == pytest.approx(2.0)
    assert heavy.model.body_subtreemass[heavy.robot_body] == pytest.approx(13.74, abs=0.01)
    heights = []
    for s in (light, heavy):  # the controller does not know the payload: the heavier trunk sags
        drive(Go1Controller(s, 0.02), (0.0, 0.0), 1.0)
        heights.append(s.data.qpos[2])
    assert heights[0] - heights[1] > 0.005


def test_lidar_sees_the_obstacles_from_the_trunk() -> None:
    rng = np.random.default_rng(0)
    obstacles = np.array([[2.0, 0.5, 0.4], [-1.5, 2.0, 0.8], [0.5, -3.0, 0.3]])
    s = scene(obstacles)
    lidar = LidarSpec()
    assert 0.3 < s.lidar_height < go1.OBSTACLE_HEIGHT
    for _ in range(5):  # the legs, a few cm from the sensor, are never seen
        pose = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)])
        np.testing.assert_allclose(
            MujocoLidar(s, lidar).scan(pose), render_scan(pose, obstacles, lidar), atol=1e-6
        )


def test_a_leg_touching_an_obstacle_is_a_collision() -> None:
    s = scene()
    foot = s.data.site_xpos[s.foot_sites[0]]  # front right, on the robot's right side (-y)
    touching = scene(np.array([[foot[0], foot[1] - 0.06, 0.05]]))
    clear = scene(np.array([[foot[0], foot[1] - 0.1, 0.05]]))
    assert touching.in_collision() and not clear.in_collision()
    geoms = [g for c in touching.data.contact[: touching.data.ncon] for g in (c.geom1, c.geom2)]
    assert touching.robot_body not in touching.model.geom_bodyid[geoms]  # a leg, not the trunk


def test_walking_into_an_obstacle_is_detected() -> None:
    s = scene(np.array([[1.5, 0.0, 0.3]]))
    controller = Go1Controller(s, 0.02)
    for _ in range(200):
        controller.step(np.array([1.0, 0.0]))
        if s.in_collision():
            break
    assert s.in_collision() and not s.fallen()
    assert 0.5 < s.pose[0] < 1.2  # the front feet reach the cylinder's surface at 1.2 m


@pytest.mark.parametrize("friction", [0.5, 1.5])
def test_walks_five_metres_straight(friction: float) -> None:
    s = scene(friction=friction, payload=1.0 if friction < 1 else -1.0)
    controller = Go1Controller(s, 0.02)
    drive(controller, (1.0, 0.0), 5.0)
    drive(controller, (0.0, 0.0), 1.0)
    x, y, yaw = s.pose
    assert x == pytest.approx(5.0, rel=0.1) and abs(y) < 0.3 and abs(yaw) < 0.1


def test_turns_ninety_degrees_in_place() -> None:
    s = scene(friction=0.5)
    controller = Go1Controller(s, 0.02)
    drive(controller, (0.0, np.pi / 2), 1.0)
    drive(controller, (0.0, 0.0), 1.0)
    assert np.degrees(s.pose[2]) == pytest.approx(90.0, abs=15.0)
    assert np.hypot(*s.pose[:2]) < 0.2


def test_comes_to_rest_from_full_speed() -> None:
    s = scene(friction=0.5)
    controller = Go1Controller(s, 0.02)
    drive(controller, (controller.max_speed, 0.0), 3.0)
    assert s.velocity[0] > 0.9 * controller.max_speed
    drive(controller, (0.0, 0.0), 2.0)
    assert np.hypot(*s.velocity[:2]) < 0.05 and abs(s.velocity[2]) < 0.05
    assert controller.standing and np.all(s.data.site_xpos[s.foot_sites, 2] < 0.03)


def random_twists(controller: Go1Controller, seconds: float, seed: int) -> None:
    """Holds a random twist of the box (15 % of them a stop) for 1 s at a time; asserts no fall."""
    rng = np.random.default_rng(seed)
    for _ in range(round(seconds)):
        twist = np.array([rng.uniform(0, controller.max_speed), rng.uniform(-2.0, 2.0)])
        drive(controller, twist if rng.random() > 0.15 else np.zeros(2), 1.0)


@pytest.mark.parametrize(
    "friction, payload",
    [
        (0.5, 1.0),
        pytest.param(0.5, -1.0, marks=pytest.mark.slow),
        pytest.param(1.5, 1.0, marks=pytest.mark.slow),
        pytest.param(1.5, -1.0, marks=pytest.mark.slow),
    ],
)
def test_does_not_fall_in_a_minute_of_random_twists(friction: float, payload: float) -> None:
    s = scene(friction=friction, payload=payload)
    random_twists(Go1Controller(s, 0.02), 60.0, seed=int(10 * friction + payload))
