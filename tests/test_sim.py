"""The MuJoCo harness: LiDAR, contacts, the robot's unmodelled dynamics, planners, episodes."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from data.failure import signed_distance
from data.geometry import LidarSpec, render_scan
from ocr_vn.spec import ControlBox
from sim.arena import SceneSpec
from sim.episode import Episode, run_episode
from sim.lidar import MujocoLidar
from sim.planners import (
    NaiveGoalSeeker,
    OccupancyGrid,
    PredictiveSampling,
    SharedDraws,
    candidate_controls,
    standard_normal_planes,
)
from sim.robots.disc import TRACKERS, DiscScene, Tracker
from sim.types import EpisodeSpec

OBSTACLES = np.array([[0.0, 0.0, 0.8], [2.0, 1.5, 0.5], [-2.2, -1.3, 0.35]])
BOX = ControlBox()


def place(scene: DiscScene, pose) -> None:
    scene.data.qpos[:3] = pose
    scene.data.qvel[:] = 0
    mujoco.mj_forward(scene.model, scene.data)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.12, 0.03)])
def test_lidar_matches_analytic_ray_circle_distances(offset) -> None:
    rng = np.random.default_rng(0)
    obstacles = np.hstack([rng.uniform(-4, 4, (8, 2)), rng.uniform(0.1, 1.0, (8, 1))])
    scene = DiscScene.build(SceneSpec(obstacles))
    lidar = LidarSpec(mounting_offset=offset)
    sensor = MujocoLidar(scene, lidar)
    for _ in range(10):
        pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)])
        if signed_distance(pose[:2], obstacles, 0.0) < 0.4:
            continue
        np.testing.assert_allclose(sensor.scan(pose), render_scan(pose, obstacles, lidar), atol=1e-6)


def test_mujoco_contact_agrees_with_geometry() -> None:
    scene = DiscScene.build(SceneSpec(OBSTACLES))
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(300):
        pose = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)])
        gap = float(signed_distance(pose[:2], OBSTACLES, 0.3))
        if abs(gap) < 1e-3:
            continue
        place(scene, pose)
        assert scene.in_collision() == (gap < 0), (pose, gap)
        checked += 1
    assert checked > 250


def run_straight(scene: DiscScene, tracker: str = "agile", accelerate: int = 100, brake: int = 200) -> float:
    """Drives at 2 m/s, then commands a stop; returns the braking distance (m)."""
    control = Tracker(scene, tracker, 0.02)
    for _ in range(accelerate):
        control.step(np.array([2.0, 0.0]))
    start = scene.pose[0]
    for _ in range(brake):
        control.step(np.array([0.0, 0.0]))
    return scene.pose[0] - start


def free_scene(**kwargs) -> DiscScene:
    return DiscScene.build(SceneSpec(np.zeros((0, 3)), start=(0.0, 0.0, 0.0), **kwargs))


def test_braking_distance_grows_as_friction_falls() -> None:
    distances = [run_straight(free_scene(friction=mu)) for mu in (1.5, 1.0, 0.5)]
    assert distances[0] < distances[1] < distances[2]
    assert distances[2] > 1.5 * distances[0]


def test_payload_changes_the_mass_and_the_response() -> None:
    light, heavy = free_scene(payload=-1.0), free_scene(payload=1.0)
    assert light.model.body_mass[light.robot_body] == pytest.approx(11.0)
    assert heavy.model.body_mass[heavy.robot_body] == pytest.approx(13.0)
    assert run_straight(heavy) > run_straight(light)
    # it takes effect in the dynamics: where the legs' force limit binds (high friction), the same
    # first step accelerates the heavier robot less
    speeds = []
    for scene in (free_scene(payload=-1.0, friction=1.5), free_scene(payload=1.0, friction=1.5)):
        Tracker(scene, "agile", 0.02).step(np.array([2.0, 0.0]))
        speeds.append(scene.velocity[0])
    assert speeds[0] > speeds[1]


def test_low_friction_drifts_in_turns() -> None:
    drift = []
    # a 2 m/s, 2 rad/s turn asks 4 m/s^2 sideways: more than mu g on a slippery floor
    for mu in (1.5, 0.3):
        scene = free_scene(friction=mu)
        control = Tracker(scene, "agile", 0.02)
        for _ in range(100):
            control.step(np.array([2.0, 0.0]))
        for _ in range(25):
            control.step(np.array([2.0, 2.0]))
        heading = np.array([np.cos(scene.pose[2]), np.sin(scene.pose[2])])
        velocity = scene.velocity[:2]
        drift.append(abs(heading[0] * velocity[1] - heading[1] * velocity[0]))  # sideways speed
    assert drift[1] > 1.4 * drift[0]


def test_trackers_differ_in_character() -> None:
    responses = {}
    for name in TRACKERS:
        scene = free_scene()
        control = Tracker(scene, name, 0.02)
        for _ in range(10):
            control.step(np.array([1.0, 0.0]))
        responses[name] = scene.velocity[0]
    assert responses["agile"] > responses["smooth"] + 0.2
    with pytest.raises(ValueError, match="available trackers"):
        Tracker(free_scene(), "sluggish", 0.02)


@pytest.mark.parametrize("oracle", ["oracle", "oracle_fixed"])
def test_naive_goal_seeker_hits_an_obstacle_on_its_path_and_the_oracle_stops_it(oracle: str) -> None:
    on_path = np.array([[0.0, 0.0, 0.8]])
    unfiltered = run_episode(EpisodeSpec(on_path, planner="NVE", filter="none", timeout=10.0))
    assert unfiltered.outcome == "collision"
    guarded = run_episode(EpisodeSpec(on_path, planner="NVE", filter=oracle, timeout=10.0))
    assert guarded.outcome != "collision" and guarded.active.any()
    assert guarded.clearance.min() > 0
    assert len(guarded.records) == len(guarded.active)
    np.testing.assert_array_equal([r.active for r in guarded.records], guarded.active)


def test_naive_goal_seeker_follows_the_papers_law() -> None:
    planner = NaiveGoalSeeker(np.array([5.0, 0.0]), BOX)

    def twist(error: float) -> np.ndarray:  # at the origin, heading -error: the goal lies at +error
        return planner(np.array([0.0, 0.0, -error]), np.full(100, 10.0))

    np.testing.assert_allclose(twist(0.3), [2.0, 2.0 * 0.3 / (np.pi / 4)])  # unsaturated turn
    np.testing.assert_allclose(twist(-1.2), [2.0, -2.0])  # drives up to pi/2, turn saturated at pi/4
    np.testing.assert_allclose(twist(np.pi / 2 + 0.05), [0.0, 2.0])  # behind: v_min


def test_cbf_keeps_its_distance() -> None:
    result = run_episode(EpisodeSpec(np.array([[0.0, 0.0, 0.8]]), planner="NVE", filter="cbf", timeout=10.0))
    assert result.outcome != "collision" and result.clearance.min() > 0


def test_collision_seeker_finds_an_obstacle() -> None:
    result = run_episode(EpisodeSpec(OBSTACLES, planner="HMN", filter="none", timeout=20.0))
    assert result.outcome == "collision"


def test_predictive_sampling_reaches_the_goal_deterministically() -> None:
    spec = EpisodeSpec(np.array([[0.0, 0.3, 0.6]]), planner="PS", filter="none", timeout=12.0, seed=3)
    first, second = run_episode(spec), run_episode(spec)
    np.testing.assert_array_equal(first.poses, second.poses)
    assert first.outcome == "success"
    assert first.metrics["v_bar"] > 0.5 and first.metrics["r_bar"] == 0.0


def test_the_planners_sampler_draws_independent_standard_normals() -> None:
    draws = standard_normal_planes(np.random.default_rng(0), (50, 4000))
    assert draws.shape == (2, 50, 4000) and draws.dtype == np.float32
    flat = draws.reshape(2, -1).astype(np.float64)  # 200,000 per plane: standard errors ~0.002
    np.testing.assert_allclose(flat.mean(axis=1), 0.0, atol=0.01)
    np.testing.assert_allclose(flat.std(axis=1), 1.0, atol=0.01)
    assert abs(np.corrcoef(flat)[0, 1]) < 0.01  # the cosine and sine planes are independent
    assert abs(np.mean(np.abs(flat) < 1.0) - 0.6827) < 0.005  # the normal's mass within one sigma


def test_planners_seeded_alike_share_draws_but_each_gets_its_own_stream(monkeypatch) -> None:
    """Replan k of a planner seeded s gets the k-th planes of default_rng(s), whichever planners
    asked before it and whatever the memo dropped in between."""
    lidar, scan = LidarSpec(), np.full(100, 10.0)
    stream = np.random.default_rng(4)
    expected = [standard_normal_planes(stream, (20, 50)) for _ in range(6)]
    memo = SharedDraws(entries=2)
    monkeypatch.setattr("sim.planners.SHARED_DRAWS", memo)
    plans = {
        name: PredictiveSampling(np.array([5.0, 0.0]), BOX, lidar, 0.3, samples=50, seed=seed, replan_every=1)
        for name, seed in (("a", 4), ("b", 4), ("c", 5))
    }
    lead = [plans["a"](np.zeros(3), scan) for _ in range(4)]  # "a" runs ahead; "b" and "c" lag
    for _ in range(2):
        plans["c"](np.zeros(3), scan)
    lag = [plans["b"](np.zeros(3), scan) for _ in range(6)]
    lead += [plans["a"](np.zeros(3), scan) for _ in range(2)]
    np.testing.assert_array_equal(lead, lag)  # the same seed, the same plans
    seen = [memo.planes(4, np.random.default_rng(4), 0, k, (20, 50))[0] for k in (4, 5)]  # kept
    for planes, reference in zip(seen, expected[4:], strict=True):
        assert np.array_equal(planes, reference) and not planes.flags.writeable
    drawn_afresh, count = memo.planes(4, np.random.default_rng(4), 0, 2, (20, 50))  # dropped: drawn again
    assert np.array_equal(drawn_afresh, expected[2]) and count == 3


def test_occupancy_grid_marks_inflated_hits() -> None:
    grid = OccupancyGrid(np.array([-5.0, -5.0]), np.array([5.0, 5.0]), 0.1, inflation=0.3)
    lidar = LidarSpec()
    obstacles = np.array([[2.0, 0.0, 0.5]])
    grid.add_scan(np.zeros(3), render_scan(np.zeros(3), obstacles, lidar), lidar)
    assert grid.occupied(np.array([[1.35, 0.0]]))[0]  # 0.15 m in front of the surface
    assert not grid.occupied(np.array([[0.9, 0.0], [-2.0, 0.0]])).any()
    # outside the map is free, beside a blocked edge cell too
    grid.blocked[-1, 50] = True
    assert grid.occupied(np.array([[4.95, 0.0]]))[0]
    assert not grid.occupied(np.array([[5.05, 0.0], [1e3, 0.0], [-1e3, -1e3]])).any()
    planner = PredictiveSampling(np.array([5.0, 0.0]), BOX, lidar, 0.3, samples=50)
    assert planner(np.zeros(3), np.full(100, 10.0)).shape == (2,)


def test_occupancy_grid_marks_the_cells_of_the_array_formula() -> None:
    """The compiled marking blocks exactly the inflated hit cells inside the map, scans that reach
    past its edges included."""
    rng, lidar = np.random.default_rng(6), LidarSpec()
    grid = OccupancyGrid(np.array([-7.0, -7.0]), np.array([7.0, 7.0]), 0.1, inflation=0.3)
    dx, dy = np.meshgrid(np.arange(-3, 4), np.arange(-3, 4), indexing="ij")
    keep = np.hypot(dx, dy) * 0.1 <= 0.3
    stencil = np.stack([dx[keep], dy[keep]], axis=-1)
    expected = np.zeros(grid.shape, dtype=bool)
    for _ in range(6):
        pose = np.array([*rng.uniform(-6.8, 6.8, 2), rng.uniform(-np.pi, np.pi)])
        scan = rng.uniform(0.2, 12.0, lidar.num_rays).clip(lidar.min_range, lidar.max_range)
        grid.add_scan(pose, scan, lidar)
        hits = scan < lidar.max_range
        angles = pose[2] + lidar.bearings()[hits]
        points = lidar.sensor_positions(pose) + scan[hits, None] * np.stack(
            [np.cos(angles), np.sin(angles)], -1
        )
        marked = (np.floor((points - grid.lo) / 0.1).astype(int)[:, None, :] + stencil).reshape(-1, 2)
        inside = np.all((marked >= 0) & (marked < grid.shape), axis=1)
        assert not inside.all()  # some marks fall off the map
        expected[marked[inside, 0], marked[inside, 1]] = True
    assert np.array_equal(grid.blocked, expected) and expected.sum() > 500


def _array_rollout(
    planner: PredictiveSampling, pose: np.ndarray, v: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rollout cost as float32 array code, the definition the compiled pass computes: the
    summed distance to the goal (N,) float64, the steps in a blocked cell (N,), and the steps whose
    point lies within 1e-4 m of a cell of the other occupancy (N,), where float32 round-off (a few
    1e-6 m here) could move it into that cell."""
    real = np.float32
    dt, x0, y0, theta0 = (real(value) for value in (planner.step_time, *pose))
    heading = np.concatenate([np.zeros((1, v.shape[1]), real), np.cumsum(w, axis=0)[:-1] * dt]) + theta0
    x = np.cumsum(v * dt * np.cos(heading), axis=0) + x0
    y = np.cumsum(v * dt * np.sin(heading), axis=0) + y0
    dx, dy = x - real(planner.goal[0]), y - real(planner.goal[1])
    distance = np.sqrt(dx * dx + dy * dy).sum(axis=0).astype(np.float64)
    blocked = planner.map.occupied_xy(x, y)
    near_edge = np.zeros_like(blocked)
    for sx, sy in itertools.product((-1e-4, 0.0, 1e-4), repeat=2):
        near_edge |= planner.map.occupied_xy(x + real(sx), y + real(sy)) != blocked
    return distance, blocked.sum(axis=0), near_edge.sum(axis=0)


def test_predictive_sampling_costs_equal_the_array_code() -> None:
    """The compiled rollout is the float32 array code: the same collision count (but where a
    point lies within round-off of a cell of the other occupancy) and the distance to float32
    round-off (1e-5 relative; a wrong step, heading or goal moves it by far more), on rollouts that
    cross blocked cells and leave the map on every side."""
    rng, lidar = np.random.default_rng(3), LidarSpec()
    planner = PredictiveSampling(np.array([5.0, 0.0]), BOX, lidar, 0.3, samples=400)
    for _ in range(5):
        pose = np.array([*rng.uniform(-6.5, 6.5, 2), rng.uniform(-np.pi, np.pi)])
        planner.map.add_scan(pose, rng.uniform(0.5, 12.0, lidar.num_rays).clip(0.2, 10.0), lidar)
    assert planner.map.blocked.any()
    for scale in (1.0, 4.0):  # 4x the box's speeds leaves the map within the horizon
        v = rng.uniform(0.0, 2.0 * scale, (20, 400)).astype(np.float32)
        w = rng.uniform(-2.0, 2.0, (20, 400)).astype(np.float32)
        pose = np.array([*rng.uniform(-6.0, 6.0, 2), rng.uniform(-np.pi, np.pi)])
        cost = planner.rollout_cost(pose, v, w)
        assert cost.dtype == np.float64
        assert (cost >= planner.collision_cost).any() and (cost < planner.collision_cost).any()
        distance, hits, near_edge = _array_rollout(planner, pose, v, w)
        assert np.mean(near_edge == 0) > 0.95  # the counts are compared exactly almost everywhere
        # the distance (< 1e3 m) and the collision_cost (1e9) per hit stay apart in float64
        got_hits = np.floor(cost / planner.collision_cost)
        assert np.all(np.abs(got_hits - hits) <= near_edge) and hits.max() > 0
        got_distance = cost - planner.collision_cost * got_hits
        np.testing.assert_array_less(np.abs(got_distance - distance), 1e-5 * (1.0 + distance))


def test_predictive_sampling_candidates_equal_the_array_code() -> None:
    """The compiled candidates are clip(draws * spread + warm, lo, hi) in float32 to one rounding
    of its terms (a fused multiply-add may round once where the array code rounds twice), clipped
    entries exactly at the bounds, and sample 0 is the warm start itself."""
    rng = np.random.default_rng(5)
    draws = standard_normal_planes(rng, (20, 300))
    spread, lo, hi = (np.array(pair, dtype=np.float32) for pair in ((0.5, 1.0), (0.0, -2.0), (2.0, 2.0)))
    warm = rng.uniform(-1.0, 2.5, (2, 20)).astype(np.float32)
    scaled = draws * spread[:, None, None]
    unclipped = scaled + warm[..., None]
    expected = np.clip(unclipped, lo[:, None, None], hi[:, None, None])
    expected[..., 0] = warm
    tolerance = np.finfo(np.float32).eps * (np.abs(scaled) + np.abs(warm[..., None]))
    candidates = candidate_controls(draws, spread, warm, lo, hi)
    assert candidates.dtype == np.float32 and candidates.shape == expected.shape
    assert np.all(np.abs(candidates.astype(np.float64) - expected) <= tolerance)
    assert np.array_equal(candidates[..., 0], warm)
    below = unclipped < lo[:, None, None] - tolerance  # clipped whichever way the sum rounds
    above = unclipped > hi[:, None, None] + tolerance
    below[..., 0] = above[..., 0] = False
    assert below.any() and above.any()  # both bounds are reached
    assert np.all(candidates[below] == np.broadcast_to(lo[:, None, None], below.shape)[below])
    assert np.all(candidates[above] == np.broadcast_to(hi[:, None, None], above.shape)[above])


def test_predictive_sampling_maps_a_scan_again_only_from_another_pose() -> None:
    lidar, obstacles = LidarSpec(), np.array([[3.0, 0.0, 0.3]])
    scan = render_scan(np.zeros(3), obstacles, lidar)
    planner = PredictiveSampling(np.array([5.0, 0.0]), BOX, lidar, 0.3, samples=50, replan_every=1)
    planner(np.zeros(3), scan, np.zeros(3))
    once = planner.map.blocked.copy()
    planner(np.array([0.1, 0.0, 0.0]), scan, np.zeros(3))  # the same scan at the next replan
    assert np.array_equal(planner.map.blocked, once)
    planner(np.zeros(3), scan, np.array([0.0, 0.0, 0.5]))  # the same ranges, read at another heading
    assert (planner.map.blocked & ~once).any()


def _phantom_cells(grid: OccupancyGrid, obstacles: np.ndarray, inflation: float) -> int:
    """Blocked cells whose centre lies farther from every obstacle than a true hit could mark:
    the inflation plus half a cell's diagonal."""
    centres = grid.lo + (np.argwhere(grid.blocked) + 0.5) * grid.resolution
    reach = inflation + grid.resolution * np.sqrt(2) / 2
    return int((signed_distance(centres, obstacles, 0.0) > reach).sum())


def test_predictive_sampling_maps_a_scan_at_the_pose_it_was_taken() -> None:
    lidar, obstacles = LidarSpec(), np.array([[3.0, 0.0, 0.3]])
    taken, now = np.zeros(3), np.array([0.0, 0.0, 0.3])  # the robot turned 0.3 rad since the scan
    scan = render_scan(taken, obstacles, lidar)
    planner = PredictiveSampling(np.array([5.0, 0.0]), BOX, lidar, 0.3, samples=50)
    planner(now, scan, taken)
    assert planner.map.occupied(np.array([[2.45, 0.0]]))[0]  # 0.25 m in front of the surface
    assert _phantom_cells(planner.map, obstacles, 0.3) == 0
    # without a scan pose the scan counts as taken now: the obstacle lands 0.3 rad to the left
    unposed = PredictiveSampling(np.array([5.0, 0.0]), BOX, lidar, 0.3, samples=50)
    unposed(now, scan)
    assert unposed.map.occupied(np.array([[2.45 * np.cos(0.3), 2.45 * np.sin(0.3)]]))[0]
    assert not unposed.map.occupied(np.array([[2.45, 0.0]]))[0]
    assert _phantom_cells(unposed.map, obstacles, 0.3) > 0


def test_an_episode_gives_the_planner_the_scans_pose() -> None:
    """PS turning past obstacles maps them where they are (scans mapped at the pose of the call
    instead put 47 blocked cells beyond the obstacles in these 3 s)."""
    episode = Episode(EpisodeSpec(OBSTACLES, planner="PS", filter="none", timeout=3.0, seed=0))
    for _ in range(episode.max_steps):
        if episode.step().outcome is not None:
            break
    grid = episode.planner.map
    assert grid.blocked.sum() > 100 and _phantom_cells(grid, OBSTACLES, episode.spec.robot_radius) == 0


def test_bad_episode_settings() -> None:
    """Unknown names fail when the episode is built, before a step runs, with the available names."""
    with pytest.raises(ValueError, match="planner 'RRT' not found"):
        Episode(EpisodeSpec(OBSTACLES, planner="RRT"))
    with pytest.raises(ValueError, match="filter 'mpc' not found; available: .*'oracle_fixed'"):
        Episode(EpisodeSpec(OBSTACLES, filter="mpc"))
    with pytest.raises(ValueError, match="policy 'wtw' not found; available: .*'agile'"):
        Episode(EpisodeSpec(OBSTACLES, policy="wtw"))
    with pytest.raises(ValueError, match="needs the exported model"):
        run_episode(EpisodeSpec(OBSTACLES, filter="ocr", timeout=0.1))


def test_walls_close_the_arena_for_lidar_and_contacts() -> None:
    scene = DiscScene.build(SceneSpec(np.zeros((0, 3)), start=(0.0, 0.0, 0.0), walls=3.0))
    scan = MujocoLidar(scene, LidarSpec()).scan()
    bearings = LidarSpec().bearings()
    # a square of half-size 3 m seen from its centre: 3 / max(|cos|, |sin|) along each ray
    np.testing.assert_allclose(
        scan, 3.0 / np.maximum(np.abs(np.cos(bearings)), np.abs(np.sin(bearings))), atol=1e-9
    )
    place(scene, [2.8, 0.0, 0.0])
    assert scene.in_collision()
    place(scene, [2.6, 0.0, 0.0])
    assert not scene.in_collision()
