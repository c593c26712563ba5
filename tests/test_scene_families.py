"""The hand-designed scene families: corridors and their doorways, box obstacles in the scene and
the clearance, floor patches of their own friction, pushes, the Go1's rough floor, the families'
draws, and the front-cone filters' settings."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from ocr_vn.spec import LidarSpec
from sim.arena import SceneSpec, box_clearance
from sim.benchmark import layouts
from sim.benchmark.conditions import IMPULSES, MAZE_PASSAGE, SLIPPERY, trial_condition
from sim.benchmark.spec import BenchmarkSpec
from sim.episode import Episode
from sim.filter_settings import FilterSettings
from sim.robots.disc import DISC_MASS, DiscScene, Tracker
from sim.types import EpisodeSpec

EMPTY = np.zeros((0, 3))
LIDAR = LidarSpec()
GO1 = pytest.mark.skipif(importlib.util.find_spec("mujoco_playground") is None, reason="no Go1 model")
PATH = [(-5.0, 0.0), (-2.0, 0.0), (-2.0, 2.0), (3.0, 2.0)]


def _centre_line(points: list[tuple[float, float]], step: float = 0.05) -> np.ndarray:
    legs = [
        np.linspace(a, b, int(math.dist(a, b) / step) + 1) for a, b in zip(points, points[1:], strict=False)
    ]
    return np.concatenate(legs)


def test_a_corridor_keeps_half_its_width_from_its_centre_line_and_is_closed() -> None:
    width = 1.4
    boxes = layouts.corridor(PATH, width, cap=0.8)  # the end walls' faces 0.7 m from the ends
    line = _centre_line(PATH)
    assert box_clearance(line, boxes).min() == pytest.approx(width / 2, abs=1e-9)
    # a step sideways of half the width plus half a wall lies inside a wall, on every leg
    assert np.all(box_clearance([(-3.5, width / 2 + 0.1), (-2.0 - width / 2 - 0.1, 1.0)], boxes) < 0)
    # the ends are walled: beyond the cap, along the first and the last leg
    assert box_clearance([(-5.0 - 0.8, 0.0), (3.0 + 0.8, 2.0)], boxes).max() < 0
    with pytest.raises(ValueError, match="along x or y"):
        layouts.wall((0.0, 0.0), (1.0, 1.0))


def test_a_doorway_narrows_the_corridor_to_its_opening() -> None:
    width, opening = 1.6, 1.0
    jambs = layouts.doorway(PATH, width, leg=2, along=2.0, opening=opening)
    assert box_clearance([(0.0, 2.0)], jambs)[0] == pytest.approx(opening / 2)
    assert layouts.doorway(PATH, width, leg=2, along=2.0, opening=width) == []


def test_boxes_are_obstacles_the_lidar_sees_and_the_clearance_counts() -> None:
    boxes = tuple(layouts.corridor(PATH, 1.4, cap=0.7))
    episode = Episode(EpisodeSpec(EMPTY, start=(-4.0, 0.0, 0.0), goal=(3.0, 2.0), boxes=boxes))
    step = episode.step(np.zeros(2))
    left = int(np.argmin(np.abs(LIDAR.bearings() - math.pi / 2)))
    assert step.scan[left] == pytest.approx(0.7, abs=1e-6)  # the wall's face, half the width away
    assert episode.clearance(np.array([[-4.0, 0.0]]))[0] == pytest.approx(0.7 - 0.3)
    # driving into the end wall behind the start is a collision
    back = Episode(EpisodeSpec(EMPTY, start=(-5.0, 0.0, math.pi), goal=(3.0, 2.0), boxes=boxes))
    outcomes = [back.step(np.array([1.0, 0.0])).outcome for _ in range(100)]
    assert "collision" in outcomes


def test_the_oracle_refuses_a_scene_with_boxes() -> None:
    with pytest.raises(ValueError, match="solved for circles"):
        Episode(EpisodeSpec(EMPTY, filter="oracle", boxes=((0.0, 2.0, 1.0, 0.1),)))


def _braking_distance(patches: tuple) -> float:
    """m the disc slides after a stop command at 2 m/s from x = -1."""
    scene = DiscScene.build(SceneSpec(EMPTY, start=(-4.0, 0.0, 0.0), patches=patches))
    tracker = Tracker(scene, "agile", 0.02)
    while scene.pose[0] < -1.0:
        tracker.step(np.array([2.0, 0.0]))
    start = scene.pose[0]
    for _ in range(150):
        tracker.step(np.zeros(2))
    return float(scene.pose[0] - start)


def test_a_slippery_patch_lengthens_the_discs_braking_where_it_lies() -> None:
    dry = _braking_distance(())
    oiled = _braking_distance(((0.0, 0.0, 2.0, 1.0, 0.1),))  # x in [-2, 2]: under the whole stop
    elsewhere = _braking_distance(((0.0, 5.0, 2.0, 1.0, 0.1),))  # beside the path
    # mu 0.1: at most 0.98 m/s^2, so at least v^2 / 2a = 2 m to stop; the dry floor is the legs' limit
    assert oiled > 1.9 > 0.5 > dry
    assert elsewhere == pytest.approx(dry)


def test_a_push_moves_a_standing_disc_to_its_left_by_about_its_impulse() -> None:
    impulse = 6.0  # N s: 0.5 m/s on the 12 kg disc
    spec = EpisodeSpec(EMPTY, start=(0.0, 0.0, math.pi / 2), goal=(50.0, 0.0), pushes=((0.2, impulse),))
    episode = Episode(spec)
    steps = [episode.step(np.zeros(2)) for _ in range(50)]
    speeds = np.array([s.velocity[:2] for s in steps])
    # heading +y, so its left is -x; before the push it stands still
    assert np.abs(speeds[:10]).max() == 0.0
    assert speeds[:, 0].min() < -0.1 and steps[-1].position[0] < -0.01
    assert -speeds[:, 0].min() < impulse / DISC_MASS  # the tracker resists while the force lasts
    with pytest.raises(ValueError, match="a push is"):
        EpisodeSpec(EMPTY, pushes=((-1.0, 2.0),))


def test_the_families_draw_their_scenes_deterministically_and_pair_their_variants() -> None:
    normal, slippery = trial_condition(0, "normal", 3, "maze"), trial_condition(0, "slippery", 3, "maze")
    assert normal.boxes == slippery.boxes and np.array_equal(normal.obstacles, slippery.obstacles)
    assert normal.patches == () and len(slippery.patches) == 1
    cx, cy, hx, hy, mu = slippery.patches[0]
    circle = slippery.obstacles[0]
    assert SLIPPERY[0] <= mu <= SLIPPERY[1] and cx + hx == pytest.approx(circle[0] - circle[2])
    for trial in range(5):
        maze = trial_condition(0, "normal", trial, "maze")
        assert np.all(box_clearance(maze.obstacles[:, :2], maze.boxes) - maze.obstacles[:, 2] >= MAZE_PASSAGE)
    # the start and the goal lie in free space in every indoor layout
    for variant in ("turns", "deadend", "corridor"):
        for trial in range(5):
            scene = trial_condition(0, variant, trial, "indoor")
            assert scene.boxes == trial_condition(0, variant, trial, "indoor").boxes
            ends = np.array([scene.start[:2], scene.goal])
            assert box_clearance(ends, scene.boxes).min() > 0.3, (variant, trial)
    # pushes and bumps add to Table III's medium scene of the same index
    medium = trial_condition(0, "medium", 7)
    for family, variant in (("push", "heavy"), ("rough", "bumps")):
        scene = trial_condition(0, variant, 7, family)
        assert np.array_equal(scene.obstacles, medium.obstacles) and scene.payload == medium.payload
    light, heavy = trial_condition(0, "light", 7, "push"), trial_condition(0, "heavy", 7, "push")
    assert [t for t, _ in light.pushes] == [t for t, _ in heavy.pushes]
    assert all(IMPULSES["heavy"][0] <= abs(j) <= IMPULSES["heavy"][1] for _, j in heavy.pushes)
    assert trial_condition(0, "none", 7, "push").pushes == ()


def test_the_front_cone_is_a_stored_setting_of_the_cone_filters_only() -> None:
    assert FilterSettings.from_config({"front_cone": 1.0}).front_cone == 1.0
    with pytest.raises(ValueError, match="front_cone"):
        FilterSettings(front_cone=0.0)
    plain = BenchmarkSpec(onnx="m.onnx", output_dir="out", filters=("none", "ocr")).stored()
    cone = BenchmarkSpec(onnx="m.onnx", output_dir="out", filters=("ocr_cone",)).stored()
    assert "front_cone" not in plain["filter_settings"]
    assert cone["filter_settings"]["front_cone"] == pytest.approx(math.pi / 2)


def test_the_disc_refuses_a_rough_floor() -> None:
    with pytest.raises(ValueError, match="legged robot"):
        DiscScene.build(SceneSpec(EMPTY, bumps=0.03))


@GO1
def test_the_go1_stands_on_bumps_and_its_feet_take_a_patchs_friction() -> None:
    import mujoco  # after sim, which chooses MUJOCO_GL for the video tests in this process

    from sim.robots.go1.model import FLAT_START, LIDAR_HEIGHT, OBSTACLE_HEIGHT, Go1Scene, bump_heights

    rough = SceneSpec(EMPTY, obstacle_height=OBSTACLE_HEIGHT, lidar_height=LIDAR_HEIGHT, bumps=0.03)
    heights = bump_heights(rough)
    assert 0.02 < heights.max() <= 0.03 and heights.min() == 0.0
    assert rough.bumps_seed == 0 and not np.array_equal(
        heights, bump_heights(SceneSpec(EMPTY, bumps=0.03, bumps_seed=1))
    )
    assert Go1Scene.build(rough).model.nhfield == 1
    patch = (-5.0, 0.0, 1.0, 1.0, 0.2)  # under the standing robot
    scene = Go1Scene.build(
        SceneSpec(EMPTY, obstacle_height=OBSTACLE_HEIGHT, lidar_height=LIDAR_HEIGHT, patches=(patch,))
    )
    for _ in range(50):
        mujoco.mj_step(scene.model, scene.data)
    patch_geom = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "patch0")
    contacts = [c for c in scene.data.contact[: scene.data.ncon] if patch_geom in (c.geom1, c.geom2)]
    assert contacts and all(c.friction[0] == pytest.approx(0.2) for c in contacts)
    assert FLAT_START > 0.5
