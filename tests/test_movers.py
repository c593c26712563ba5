"""Moving obstacles: people and a dropped box in the MuJoCo scene, seen by the LiDAR, counted in
collisions and the clearance, drawn as scenes of the ``moving`` family and run by the benchmark."""

from __future__ import annotations

import csv
import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ocr_vn.spec import LidarSpec
from sim.benchmark.conditions import PERSON_CLEARANCE, PERSON_RADIUS, PERSON_SPEEDS, trial_condition
from sim.benchmark.lockstep import run_lockstep
from sim.benchmark.runner import aggregate, benchmark
from sim.benchmark.spec import BenchmarkSpec
from sim.episode import Episode, episode_result, run_episode
from sim.movers import Mover, box_distance
from sim.types import EpisodeSpec

EMPTY = np.zeros((0, 3))
LIDAR = LidarSpec()
AHEAD = int(np.argmin(np.abs(LIDAR.bearings())))  # the ray along the heading


def standing_episode(movers: tuple[Mover, ...], policy: str = "agile") -> Episode:
    """A robot at the origin facing +x that is told to stand still."""
    return Episode(EpisodeSpec(EMPTY, policy=policy, start=(0.0, 0.0, 0.0), goal=(50.0, 0.0), movers=movers))


def test_a_person_walks_its_path_at_its_speed_and_a_loop_closes() -> None:
    line = Mover("person", 0.25, ((0.0, 0.0), (2.0, 0.0)), speed=0.5, start_time=1.0)
    assert line.position(0.0).tolist() == [0.0, 0.0]  # waits at its first point
    assert line.position(3.0) == pytest.approx([1.0, 0.0])
    assert line.position(60.0) == pytest.approx([2.0, 0.0])  # stands at its last
    loop = Mover("person", 0.25, ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)), speed=1.0, loop=True)
    assert loop.position(2.0 + np.sqrt(2.0)) == pytest.approx([0.0, 0.0])  # back where it began
    assert loop.position(2.5) == pytest.approx([1 - 0.5 / np.sqrt(2), 1 - 0.5 / np.sqrt(2)])


def test_bad_movers_are_refused_with_the_value() -> None:
    with pytest.raises(ValueError, match="kind 'cat'"):
        Mover("cat", 0.25)
    with pytest.raises(ValueError, match="positive length"):
        Mover("box", 0.0)
    with pytest.raises(ValueError, match="waypoints"):
        Mover("person", 0.25)


def test_the_lidar_sees_a_person_where_it_walks_and_the_clearance_follows_it() -> None:
    person = Mover("person", 0.25, ((3.0, 0.0), (1.0, 0.0)), speed=1.0)
    episode = standing_episode((person,))
    steps = [episode.step(np.zeros(2)) for _ in range(51)]  # 1 s: scans at 0, 0.1, ..., 1.0 s
    # the ray along the heading meets the person's near side: centre - radius
    assert steps[0].scan[AHEAD] == pytest.approx(3.0 - 0.25, abs=1e-6)
    assert steps[50].scan[AHEAD] == pytest.approx(2.0 - 0.25, abs=1e-6)
    result = episode_result(episode, steps)
    assert result.movers.shape == (51, 1, 3)
    assert result.clearance[50] == pytest.approx(2.0 - 0.25 - 0.3, abs=1e-6)


def test_a_person_who_walks_into_a_standing_robot_is_a_collision_but_not_a_moving_one() -> None:
    person = Mover("person", 0.25, ((2.0, 0.0), (-2.0, 0.0)), speed=1.0)
    episode = standing_episode((person,))
    steps = []
    while not steps or steps[-1].outcome is None:
        steps.append(episode.step(np.zeros(2)))
    result = episode_result(episode, steps)
    assert result.outcome == "collision"
    assert result.metrics["contact_speed"] < 0.05
    row = {"difficulty": "people", "planner": "NVE", "policy": "agile", "filter": "none", "delta": None}
    rows = [
        {**row, "outcome": "collision", "contact_speed": result.metrics["contact_speed"]},
        {**row, "outcome": "collision", "contact_speed": 1.5},
        {**row, "outcome": "success", "contact_speed": None},
    ]
    for r in rows:
        r.update(dict.fromkeys(("v_bar", "r_bar", "q_bar", "stall"), 0.0))
    (cell,) = aggregate(rows)
    assert cell["collision"] == pytest.approx(2 / 3) and cell["collision_moving"] == pytest.approx(1 / 3)


def test_the_box_hides_until_its_drop_then_stands_its_gap_ahead_square_to_the_heading() -> None:
    box = Mover("box", 0.25, drop_time=0.5, drop_gap=1.2)
    episode = Episode(EpisodeSpec(EMPTY, start=(0.0, 0.0, 0.7), goal=(50.0, 0.0), movers=(box,)))
    steps = [episode.step(np.zeros(2)) for _ in range(30)]
    assert steps[20].scan[AHEAD] == LIDAR.max_range  # 0.4 s: nothing yet
    assert not np.isfinite(steps[20].movers[0, 0])
    # from the disc's centre: its radius, then the gap, to the box's face
    assert steps[25].scan[AHEAD] == pytest.approx(0.3 + 1.2, abs=1e-6)
    assert steps[25].movers[0, 2] == pytest.approx(0.7)
    assert box_distance(np.zeros((1, 2)), steps[25].movers[0], 0.25)[0] == pytest.approx(1.5)


def test_box_distance_is_signed_and_rotates_with_the_box() -> None:
    place = np.array([1.0, 0.0, np.pi / 4])
    half = 0.5
    corner = np.array([[1.0 + np.sqrt(2) * half, 0.0]])  # turned 45 degrees, a corner points along +x
    assert box_distance(place[None, :2], place, half)[0] == pytest.approx(-half)
    assert box_distance(corner, place, half)[0] == pytest.approx(0.0, abs=1e-9)
    assert box_distance(np.array([[1.0, 2.0]]), place, half)[0] == pytest.approx(2.0 - np.sqrt(2) * half)


def test_episodes_with_movers_run_the_same_alone_and_in_lockstep() -> None:
    people = trial_condition(0, "people", 1, "moving")
    drop = trial_condition(0, "boxdrop", 1, "moving")
    specs = [
        EpisodeSpec(c.obstacles, c.payload, c.friction, planner=p, filter="cbf", timeout=8.0, movers=c.movers)
        for c in (people, drop)
        for p in ("NVE", "PS")
    ]
    for alone, together in zip([run_episode(s) for s in specs], run_lockstep(specs), strict=True):
        assert alone.outcome == together.outcome
        np.testing.assert_array_equal(alone.poses, together.poses)
        np.testing.assert_array_equal(alone.movers, together.movers)


def test_moving_scenes_are_pure_and_keep_the_walks_clear_of_the_circles() -> None:
    a, b = trial_condition(3, "people", 7, "moving"), trial_condition(3, "people", 7, "moving")
    assert np.array_equal(a.obstacles, b.obstacles) and a.movers == b.movers
    assert not np.array_equal(a.obstacles, trial_condition(3, "hard", 7).obstacles)
    for i in range(30):
        scene = trial_condition(0, "people", i, "moving")
        assert len(scene.movers) == 2 and PERSON_SPEEDS[0] <= scene.obstacle_speed <= PERSON_SPEEDS[1]
        for person in scene.movers:
            for p, q in person.segments():
                t = np.linspace(0, 1, 200)[:, None]
                walk = p + t * (q - p)
                for cx, cy, r in scene.obstacles:
                    gap = np.hypot(*(walk - (cx, cy)).T).min() - r
                    assert gap >= PERSON_RADIUS + PERSON_CLEARANCE - 1e-6
    drop = trial_condition(0, "boxdrop", 0, "moving")
    assert drop.drop_gap is not None and drop.obstacle_speed is None
    with pytest.raises(ValueError, match="'hard' not found in family 'moving'"):
        trial_condition(0, "hard", 0, "moving")
    with pytest.raises(ValueError, match="family 'attic' not found"):
        trial_condition(0, "easy", 0, "attic")


def test_a_family_names_its_variants_and_only_a_motion_filters_folder_stores_its_settings() -> None:
    with pytest.raises(ValueError, match=r"benchmark.difficulties: \['easy'\] not found"):
        BenchmarkSpec(onnx="m.onnx", output_dir="x", family="moving", difficulties=("easy",))
    table = BenchmarkSpec(onnx="m.onnx", output_dir="x", filters=("none", "ocr"))
    moving = replace(table, family="moving", difficulties=("people",), filters=("ocr_speed_scan",))
    assert "family" not in table.stored() and moving.stored()["family"] == "moving"
    assert "obstacle_speed" not in table.stored()["filter_settings"]
    assert moving.stored()["filter_settings"]["obstacle_window"] == 0.5


@pytest.mark.skipif(importlib.util.find_spec("mujoco_playground") is None, reason="no Go1 model")
def test_the_go1_sees_a_person_and_its_robot_geoms_leave_the_movers_out() -> None:
    person = Mover("person", 0.25, ((3.0, 0.0), (2.0, 0.0)), speed=0.5)
    episode = standing_episode((person,), policy="go1")
    scene = episode.scene
    mover_bodies = {i for i in range(scene.model.nbody) if scene.model.body_mocapid[i] >= 0}
    assert mover_bodies and not mover_bodies & set(scene.model.geom_bodyid[scene.robot_geoms].tolist())
    step = episode.step(np.zeros(2))
    assert step.scan[AHEAD] == pytest.approx(3.0 - 0.25 - scene.pose[0], abs=0.02)
    assert step.outcome is None


def test_a_moving_benchmark_reports_people_by_speed_and_the_box_by_its_gap(
    compose_config, exported_smoke: Path, tmp_path: Path
) -> None:
    cfg = compose_config(
        "sim",
        [
            "experiment=smoke", "sim=moving", f"paths.artifacts={exported_smoke}",
            f"benchmark.output_dir={tmp_path}",
            "benchmark.difficulties=[people,boxdrop]", "benchmark.filters=[none,ocr_speed_bound]",
            "benchmark.trials=1", "benchmark.timeout=6.0",
        ],
    )  # fmt: skip
    benchmark(cfg)
    with open(tmp_path / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["difficulty"] for r in rows} == {"people", "boxdrop"}
    assert all(float(r["obstacle_speed"]) > 0 for r in rows if r["difficulty"] == "people")
    assert all(float(r["drop_gap"]) > 0 for r in rows if r["difficulty"] == "boxdrop")
    stops = json.loads((tmp_path / "stopping.json").read_text())
    assert stops["agile"]["speed"] == pytest.approx(2.0, abs=0.01) and stops["agile"]["braking"] > 0
    report = (tmp_path / "report.md").read_text()
    assert "collision while moving" in report and "## The box drop" in report
    assert (tmp_path / "speed.png").stat().st_size > 0
    assert json.loads((tmp_path / "settings.json").read_text())["family"] == "moving"


def test_one_episode_of_a_family_scene_is_the_benchmarks_and_its_replay_places_the_movers(
    compose_config,
) -> None:
    from sim.apps.episode import episode_from_config
    from sim.viz.body import place, replay_scene

    cfg = compose_config(
        "episode",
        ["scene.family=moving", "scene.variant=people", "scene.trial=4", "filter.name=none", "timeout=3.0"],
    )
    spec = episode_from_config(cfg)
    condition = trial_condition(0, "people", 4, "moving")
    settings = BenchmarkSpec(onnx="m.onnx", output_dir="x", family="moving", difficulties=("people",))
    benchmark_spec = next(
        s for s in settings.episodes(condition, 4) if s.filter == "none" and s.planner == "PS"
    )
    assert spec.movers == benchmark_spec.movers and spec.seed == benchmark_spec.seed == 4
    result = run_episode(spec)
    scene = replay_scene(spec)
    body = scene.model.body("mover1").id
    for step in (0, len(result.poses) - 1):
        place(scene, result, step)
        np.testing.assert_allclose(scene.data.xpos[body, :2], result.movers[step, 1, :2])


def test_the_log_draws_each_mover_where_it_was_and_no_box_before_its_drop(tmp_path: Path) -> None:
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    from sim.viz.log import write_log

    box = Mover("box", 0.25, drop_time=0.5, drop_gap=1.2)
    person = Mover("person", 0.25, ((3.0, 2.0), (3.0, -2.0)), speed=1.0)
    spec = EpisodeSpec(EMPTY, start=(0.0, 0.0, 0.0), goal=(50.0, 0.0), timeout=1.0, movers=(box, person))
    result = run_episode(spec)
    with open(write_log(spec, result, tmp_path / "movers.mcap"), "rb") as f:
        updates = [json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == "/movers"]
    assert len(updates) == len(result.poses)
    early, late = updates[10], updates[-1]  # 0.2 s: the box still hidden; 1 s: both shown
    assert [e["id"] for e in early["entities"]] == ["mover1"] and early["deletions"]
    shown = {e["id"]: e for e in late["entities"]}
    assert shown["mover0"]["cubes"][0]["pose"]["position"]["x"] == pytest.approx(result.movers[-1, 0, 0])
    assert shown["mover1"]["cylinders"][0]["pose"]["position"]["y"] == pytest.approx(result.movers[-1, 1, 1])
