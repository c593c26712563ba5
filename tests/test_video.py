"""The episode video (sim.video): real episodes, rendered by MuJoCo off-screen (EGL), read back."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from dataclasses import replace

import imageio.v3 as iio
import numpy as np
import pytest

from sim.arena import DISC_HEIGHT as HEIGHT
from sim.arena import SceneSpec
from sim.episode import run_episode, scan_steps
from sim.robots import POLICIES
from sim.robots.disc import DiscScene
from sim.robots.go1.model import LEGS, LIDAR_MOUNT_Z, Go1Scene
from sim.types import EpisodeSpec
from sim.viz.body import place, replay_scene, scan_heights
from sim.viz.video import (
    ARTICULATED_FOLLOW_DISTANCE,
    FOLLOW_DISTANCE,
    arena_view,
    frame_steps,
    project,
    render_frames,
    write_video,
)

WIDTH, HEIGHT_PX, PANEL = 160, 120, 120  # small frames: without a GPU, MuJoCo renders in software
FPS = 10
FOVY = 45.0  # deg, MuJoCo's default free-camera field of view, which the scene keeps
OFF_PATH = np.array([[0.0, 2.0, 0.5], [2.0, -2.0, 0.6]])  # both in LiDAR range, neither on the path


def moving_spec(obstacles: np.ndarray = OFF_PATH, timeout: float = 3.0) -> EpisodeSpec:
    """NVE drives straight from (-5, 0) towards (5, 0): about 5.7 m in 3 s, past both obstacles."""
    return EpisodeSpec(obstacles, start=(-5.0, 0.0, 0.0), goal=(5.0, 0.0), planner="NVE", timeout=timeout)


@pytest.fixture(scope="module")
def moving():
    spec = moving_spec()
    return spec, run_episode(spec)


def robot_pixels(view: np.ndarray) -> np.ndarray:
    """(n, 2) (row, column) of the robot disc's blue (rgba 0.2 0.4 0.8, lit) in an RGB view."""
    r, g, b = (view[..., i].astype(int) for i in range(3))
    return np.argwhere((b > 180) & (b - r > 100) & (b - g > 50))


def orange_pixels(view: np.ndarray) -> int:
    """How many pixels have the hit rays' orange (1, 0.5, 0)."""
    r, g, b = (view[..., i].astype(int) for i in range(3))
    return int(((r > 180) & (g > 0.35 * r) & (g < 0.65 * r) & (b < 0.25 * r)).sum())


def trail_pixels(view: np.ndarray) -> tuple[int, int]:
    """How many pixels have the trail's green (nominal) and red (filtered)."""
    r, g, b = (view[..., i].astype(int) for i in range(3))
    green = (g > 150) & (g - r > 80) & (g - b > 60)
    red = (r > 150) & (g < 0.5 * r) & (np.abs(g - b) < 30)  # blended with the floor; not the orange
    return int(green.sum()), int(red.sum())


def test_the_scene_keeps_the_default_field_of_view(moving) -> None:
    spec, _ = moving
    assert DiscScene.build(SceneSpec(spec.obstacles)).model.vis.global_.fovy == FOVY


def test_frames_are_taken_in_sim_time() -> None:
    np.testing.assert_array_equal(frame_steps(10, 0.02, 25), [0, 2, 4, 6, 8])
    # 30 fps of 0.02 s steps: frame k shows step floor(k / 0.6), the last frame within the episode
    np.testing.assert_array_equal(frame_steps(10, 0.02, 30), [0, 1, 3, 5, 6, 8])
    np.testing.assert_array_equal(frame_steps(1, 0.02, 25), [0])


@pytest.mark.parametrize("camera", ["arena", "follow"])
def test_the_robot_is_in_every_frame_where_the_camera_puts_it(moving, camera: str) -> None:
    spec, result = moving
    assert np.hypot(*(result.poses[-1, :2] - result.poses[0, :2])) > 5.0  # it crosses the arena
    steps = frame_steps(len(result.poses), spec.control_period, FPS)
    frames = list(render_frames(spec, result, camera, FPS, WIDTH, HEIGHT_PX, panel_width=0))
    assert len(frames) == len(steps) == 30
    centre = np.array([HEIGHT_PX / 2, WIDTH / 2])
    if camera == "arena":
        lookat, distance = arena_view(spec, result, FOVY, WIDTH / HEIGHT_PX)
        top = np.column_stack([result.poses[steps, :2], np.full(len(steps), HEIGHT)])
        xy = project(top, lookat, distance, FOVY, WIDTH / HEIGHT_PX)
        expected = np.column_stack([(1 - xy[:, 1]) * HEIGHT_PX / 2, (1 + xy[:, 0]) * WIDTH / 2])
    else:
        expected = np.tile(centre, (len(steps), 1))
    for frame, where in zip(frames, expected, strict=True):
        assert frame.shape == (HEIGHT_PX, WIDTH, 3) and frame.dtype == np.uint8
        pixels = robot_pixels(frame)
        assert len(pixels) >= 10, "the robot is not in the frame"
        # the disc's top face, projected with the camera's own model, is where MuJoCo drew it
        np.testing.assert_allclose(pixels.mean(axis=0), where, atol=4.0)


def test_the_mp4_holds_every_frame_beside_the_panel_and_the_cursor_moves(moving, tmp_path) -> None:
    spec, result = moving
    path = write_video(
        spec, result, tmp_path / "videos" / "episode.mp4", "follow", FPS, WIDTH, HEIGHT_PX, PANEL
    )
    assert path == tmp_path / "videos" / "episode.mp4"
    assert [p.name for p in path.parent.iterdir()] == ["episode.mp4"]  # no temporary left behind
    video = iio.imread(path)
    assert video.shape == (30, HEIGHT_PX, WIDTH + PANEL, 3)
    for frame in video:
        assert len(robot_pixels(frame[:, :WIDTH])) >= 10
    # the cursor (rgb 30 60 220, the height of each plot) moves at a constant rate with sim time
    cursor = [
        np.flatnonzero((frame[:, WIDTH:] == (30, 60, 220)).all(axis=2).sum(axis=0) > 10).mean()
        for frame in render_frames(spec, result, "follow", FPS, WIDTH, HEIGHT_PX, PANEL)
    ]
    t = frame_steps(len(result.poses), spec.control_period, FPS) * spec.control_period
    slope, offset = np.polyfit(t, cursor, 1)
    assert slope * t[-1] > PANEL / 3
    np.testing.assert_allclose(cursor, slope * t + offset, atol=1.0)


def test_the_goal_is_drawn_in_the_arena_view(moving) -> None:
    spec, result = moving
    frame = next(render_frames(spec, result, "arena", FPS, WIDTH, HEIGHT_PX, panel_width=0))
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    gold = np.argwhere((r > 180) & (g > 0.7 * r) & (b < 0.4 * r))
    lookat, distance = arena_view(spec, result, FOVY, WIDTH / HEIGHT_PX)
    x, y = project(np.array([[*spec.goal, 0.0]]), lookat, distance, FOVY, WIDTH / HEIGHT_PX)[0]
    assert len(gold) >= 10
    np.testing.assert_allclose(gold.mean(axis=0), [(1 - y) * HEIGHT_PX / 2, (1 + x) * WIDTH / 2], atol=4.0)


def test_hit_rays_are_orange_and_misses_are_not(moving) -> None:
    spec, result = moving
    assert (result.scans < 10.0).any(axis=1).all()  # every scan sees an obstacle
    for frame in render_frames(spec, result, "follow", FPS, WIDTH, HEIGHT_PX, panel_width=0):
        assert orange_pixels(frame) >= 5
    empty = moving_spec(np.array([[0.0, 15.0, 0.5]]), timeout=1.0)  # 14.5 m away
    empty_result = run_episode(empty)
    assert (empty_result.scans == 10.0).all()  # nothing in range: every ray reads max range
    for frame in render_frames(empty, empty_result, "follow", FPS, WIDTH, HEIGHT_PX, panel_width=0):
        assert orange_pixels(frame) == 0


def test_the_trail_is_green_while_nominal_and_red_while_filtered(moving) -> None:
    """The last frame, twice the size (the 8 cm trail is a pixel wide at 160 px)."""
    spec, result = moving
    assert not result.active.any()
    *_, last = render_frames(spec, result, "arena", FPS, 2 * WIDTH, 2 * HEIGHT_PX, panel_width=0)
    green, red = trail_pixels(last)
    assert green >= 20 and red == 0
    # the CBF on an obstacle in the way is active at every step: all of the trail is red
    blocked = EpisodeSpec(
        np.array([[0.0, 0.0, 0.8]]), start=(-2.5, 0.0, 0.0), goal=(2.5, 0.0), filter="cbf", timeout=3.0
    )
    blocked_result = run_episode(blocked)
    assert blocked_result.active.all()
    *_, last = render_frames(blocked, blocked_result, "arena", FPS, 2 * WIDTH, 2 * HEIGHT_PX, panel_width=0)
    green, red = trail_pixels(last)
    assert red >= 20 and green == 0


def test_bad_arguments_name_the_value(moving) -> None:
    spec, result = moving
    with pytest.raises(ValueError, match=r"camera 'top' not found; available: \('arena', 'follow'\)"):
        render_frames(spec, result, camera="top")
    with pytest.raises(ValueError, match="width must be an even number of pixels.*got 161"):
        render_frames(spec, result, width=161)
    with pytest.raises(ValueError, match="fps must be an integer >= 1, got 0"):
        render_frames(spec, result, fps=0)


def test_importing_the_writers_loads_no_renderer_panel_or_log_library() -> None:
    """Off costs nothing: the modules load their heavy parts only when a video or a log is made."""
    code = (
        "import sys, sim.viz.video, sim.viz.log; "
        "print([m for m in ('matplotlib', 'imageio_ffmpeg', 'mcap') if m in sys.modules])"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == "[]"


needs_go1 = pytest.mark.skipif(
    importlib.util.find_spec("mujoco_playground") is None,  # located, never imported (sim.robots.go1)
    reason="the Go1 model: pip install --no-deps playground==0.2.0",
)
GO1_WIDTH, GO1_HEIGHT = 320, 240  # the legs are a few pixels wide here


def leg_pixels(view: np.ndarray) -> np.ndarray:
    """(rows, columns) bool: the Go1's legs (rgba 0.15 0.15 0.2, lit, under the grey rays): a grey
    darker than the floor, neither the trunk's blue nor the trail's green (no obstacle in view)."""
    r, g, b = (view[..., i].astype(int) for i in range(3))
    return (r + g + b < 450) & (np.abs(r - g) < 15) & (b - r < 25)


@pytest.fixture(scope="module")
def walking():
    """The Go1 trotting for 1.5 s on an empty floor (nothing dark in view but its legs)."""
    spec = EpisodeSpec(np.zeros((0, 3)), planner="NVE", policy="go1", start=(-5.0, 0.0, 0.0), timeout=1.5)
    return spec, run_episode(spec)


def pixel_of(points: np.ndarray, lookat: np.ndarray, distance: float) -> np.ndarray:
    """(n, 2) (row, column) of world points in a follow frame of GO1_WIDTH x GO1_HEIGHT."""
    xy = project(points, lookat, distance, FOVY, GO1_WIDTH / GO1_HEIGHT)
    return np.column_stack([(1 - xy[:, 1]) * GO1_HEIGHT / 2, (1 + xy[:, 0]) * GO1_WIDTH / 2])


@needs_go1
def test_the_go1_is_replayed_from_its_joints_where_its_knees_and_feet_were(walking) -> None:
    """The follow frame shows the legs where the recorded qpos puts them, and they move; the same
    poses replayed as the disc of before show the disc's blue there instead."""
    spec, result = walking
    steps = frame_steps(len(result.poses), spec.control_period, FPS)
    frames = list(render_frames(spec, result, "follow", FPS, GO1_WIDTH, GO1_HEIGHT, panel_width=0))
    disc_style = replace(spec, policy="agile")  # the disc at the same poses: what the video drew before
    discs = list(
        render_frames(disc_style, replace(result, qpos=None), "follow", FPS, GO1_WIDTH, GO1_HEIGHT, 0)
    )
    scene = Go1Scene.build(POLICIES["go1"].arena(spec))
    calves = [scene.model.body(f"{leg}_calf").id for leg in LEGS]  # (no mujoco import before sim's EGL)
    found, masks = [], []
    for frame, disc, step in zip(frames, discs, steps, strict=True):
        place(scene, result, step)
        knees, feet = scene.data.xpos[calves], scene.data.site_xpos[scene.foot_sites]
        assert (knees[:, 2] > 0.1).all()  # the knees are well above the floor
        lookat = np.array([*result.poses[step, :2], 0.0])
        legs, disc_legs = leg_pixels(frame), leg_pixels(disc)
        masks.append(legs)
        assert len(robot_pixels(disc)) > 100
        for row, column in pixel_of(np.concatenate([knees, feet]), lookat, ARTICULATED_FOLLOW_DISTANCE):
            r, c = round(row), round(column)
            found.append(legs[r - 2 : r + 3, c - 2 : c + 3].any())
        points = np.concatenate([knees, feet])
        under = np.hypot(*(points[:, :2] - result.poses[step, :2]).T) < spec.robot_radius - 0.03
        assert under.sum() >= 4  # the hind knees stick out behind the disc
        for row, column in pixel_of(points[under], lookat, FOLLOW_DISTANCE):
            red, _, blue = disc[round(row), round(column)].astype(int)
            assert blue - red > 40 and not disc_legs[round(row), round(column)]
    assert np.mean(found) > 0.9, np.mean(found)  # the rays' lines cross a few of them
    # the legs move: the dark pixels (in the robot-centred frame) change from frame to frame
    changed = [
        np.logical_xor(a, b).sum() / max(a.sum(), 1) for a, b in zip(masks[:-1], masks[1:], strict=True)
    ]
    assert np.median(changed) > 0.2, changed


@needs_go1
def test_the_go1s_rays_leave_from_its_lidar_at_the_height_it_scanned_from(walking) -> None:
    spec, result = walking
    scene = replay_scene(spec)
    heights = scan_heights(spec, result, scene)
    scanned = scan_steps(spec, len(result.poses))
    np.testing.assert_array_equal(scanned[:7], [0, 0, 0, 0, 0, 5, 5])  # a scan every 0.1 s
    np.testing.assert_allclose(heights, result.qpos[scanned, 2] + LIDAR_MOUNT_Z, atol=1e-12)
    assert 0.33 < heights.min() and np.ptp(heights) > 0.002  # above the trunk, bobbing with the gait


@needs_go1
def test_a_go1_result_without_its_joints_is_refused(walking) -> None:
    spec, result = walking
    with pytest.raises(ValueError, match=r"result.qpos must be \(75, 19\).*got None"):
        render_frames(spec, replace(result, qpos=None))
