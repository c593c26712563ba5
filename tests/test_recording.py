"""The episode log (sim.viz.log): real episodes written to MCAP and read back with mcap's reader."""

from __future__ import annotations

import base64
import importlib.util
import json
import math
import sys

import numpy as np
import pytest

from ocr_vn.spec import LidarSpec
from sim.episode import run_episode, scan_steps
from sim.lidar import scan_points
from sim.robots import POLICIES
from sim.robots.go1.model import LEGS, LIDAR_MOUNT_Z, OBSTACLE_HEIGHT, Go1Scene
from sim.types import EpisodeSpec
from sim.viz.body import place
from sim.viz.log import ROBOT_TOPICS, TOPICS, write_log

OBSTACLES = np.array([[0.0, 0.0, 0.8], [1.5, 1.8, 0.4]])


def blocked_spec(filter: str) -> EpisodeSpec:
    """NVE from (-2.5, 0) at an obstacle on its way: the filter takes over within the 3 s."""
    return EpisodeSpec(OBSTACLES, start=(-2.5, 0.0, 0.0), goal=(2.5, 0.0), filter=filter, timeout=3.0)


@pytest.fixture(scope="module")
def oracle():
    """An episode with records: the oracle keeps a ``FilterRecord`` per step (exact V, bound, slack)."""
    spec = blocked_spec("oracle_fixed")
    result = run_episode(spec)
    assert len(result.records) == len(result.poses) == 150 and 0 < result.active.sum() < 150
    return spec, result


def read(path) -> dict[str, list[tuple[int, dict]]]:
    """Every message of the file by topic: (log time ns, decoded JSON), in log-time order."""
    from mcap.reader import make_reader

    messages: dict[str, list[tuple[int, dict]]] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema.name == TOPICS[channel.topic] and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return messages


def test_scan_points_put_each_reading_along_its_bearing_from_the_sensor() -> None:
    lidar = LidarSpec(num_rays=4, max_range=5.0, mounting_offset=(0.1, 0.0))
    pose = np.array([1.0, 2.0, math.pi / 2])  # facing +y: the sensor sits at (1, 2.1)
    points, hits = scan_points(np.array([1.0, 2.0, 5.0, 3.0]), pose, lidar)
    # bearings -pi, -pi/2, 0, pi/2 relative to the heading: -y, +x, +y, -x in the world
    np.testing.assert_allclose(points, [[1.0, 1.1], [3.0, 2.1], [1.0, 7.1], [-2.0, 2.1]], atol=1e-12)
    np.testing.assert_array_equal(hits, [True, True, False, True])
    with pytest.raises(ValueError, match=r"expected scans \(\.\.\., 4\) and scan poses \(\.\.\., 3\)"):
        scan_points(np.ones(5), pose, lidar)


def test_the_log_reads_back_with_every_step_and_the_same_numbers(oracle, tmp_path) -> None:
    pytest.importorskip("mcap", reason="the log's extra: pip install -e '.[log]'")
    spec, result = oracle
    path = write_log(spec, result, tmp_path / "logs" / "episode.mcap")
    assert [p.name for p in path.parent.iterdir()] == ["episode.mcap"]  # no temporary left behind
    messages = read(path)
    steps = len(result.poses)
    assert {topic: len(m) for topic, m in messages.items()} == {
        "/scene": 1, "/tf": steps, "/robot/pose": steps, "/lidar/points": steps, "/control": steps,
        "/filter": steps,
    }  # fmt: skip
    times = [round(k * spec.control_period * 1e9) for k in range(steps)]
    for topic in ("/tf", "/robot/pose", "/lidar/points", "/control", "/filter"):
        assert [t for t, _ in messages[topic]] == times
    control = [m for _, m in messages["/control"]]
    # JSON keeps a float64 exactly: the twists are the episode's, bit for bit
    np.testing.assert_array_equal([[m["nominal"]["v"], m["nominal"]["w"]] for m in control], result.nominal)
    np.testing.assert_array_equal([[m["applied"]["v"], m["applied"]["w"]] for m in control], result.applied)
    np.testing.assert_array_equal([m["active"] for m in control], result.active)
    np.testing.assert_array_equal([[m["pose"][k] for k in ("x", "y", "yaw")] for m in control], result.poses)
    np.testing.assert_array_equal([m["clearance"] for m in control], result.clearance)
    records = [m for _, m in messages["/filter"]]
    np.testing.assert_array_equal([m["value"] for m in records], [r.value for r in result.records])
    np.testing.assert_array_equal([m["delta"] for m in records], [r.delta for r in result.records])
    np.testing.assert_array_equal([[m["bound"]["xy"], m["bound"]["theta"]] for m in records], result.bounds)
    np.testing.assert_array_equal([m["slack"] for m in records], [r.slack for r in result.records])
    np.testing.assert_array_equal([m["gradient"] for m in records], [r.grad for r in result.records])
    np.testing.assert_array_equal([m["active"] for m in records], result.active)
    assert any(m["slack"] > 0 for m in records) or not any(m["active"] for m in records)
    # the true pose as a quaternion about z
    for (_, tf), pose in zip(messages["/tf"], result.poses, strict=True):
        assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "base_link")
        rotation = tf["rotation"]
        assert math.isclose(2 * math.atan2(rotation["z"], rotation["w"]), pose[2], abs_tol=1e-12)
        assert (tf["translation"]["x"], tf["translation"]["y"]) == (pose[0], pose[1])


def test_the_scan_in_the_log_lies_on_the_obstacles_in_the_world(oracle, tmp_path) -> None:
    pytest.importorskip("mcap", reason="the log's extra: pip install -e '.[log]'")
    spec, result = oracle
    messages = read(write_log(spec, result, tmp_path / "episode.mcap"))
    hits_seen = 0
    for k, (_, cloud) in enumerate(messages["/lidar/points"]):
        assert cloud["frame_id"] == "world" and cloud["point_stride"] == 20
        assert [f["name"] for f in cloud["fields"]] == ["x", "y", "z", "range", "hit"]
        points = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 5)
        assert len(points) == 100
        np.testing.assert_allclose(points[:, 3], result.scans[k], rtol=1e-6)
        hit = points[:, 4] == 1
        np.testing.assert_array_equal(hit, result.scans[k] < 10.0)
        # MuJoCo's ray casts, moved to the world by the scan's pose, end on an obstacle's circle
        gaps = (
            np.hypot(*(points[hit, None, :2] - OBSTACLES[None, :, :2]).transpose(2, 0, 1)) - OBSTACLES[:, 2]
        )
        np.testing.assert_allclose(np.abs(gaps).min(axis=1), 0.0, atol=1e-5)
        hits_seen += int(hit.sum())
    assert hits_seen > 1000


def test_scene_and_metadata_describe_the_episode(oracle, tmp_path) -> None:
    pytest.importorskip("mcap", reason="the log's extra: pip install -e '.[log]'")
    from mcap.reader import make_reader

    spec, result = oracle
    path = write_log(spec, result, tmp_path / "episode.mcap")
    (_, scene), *_ = read(path)["/scene"]
    cylinders = scene["entities"][0]["cylinders"]
    circles = [
        (c["pose"]["position"]["x"], c["pose"]["position"]["y"], c["size"]["x"] / 2) for c in cylinders
    ]
    assert circles == [*map(tuple, OBSTACLES.tolist()), (*spec.goal, spec.goal_radius)]
    with open(path, "rb") as stream:
        (metadata,) = make_reader(stream).iter_metadata()
    assert metadata.name == "episode"
    assert metadata.metadata["outcome"] == result.outcome and metadata.metadata["filter"] == "oracle_fixed"
    np.testing.assert_array_equal(json.loads(metadata.metadata["obstacles"]), OBSTACLES)


def test_the_go1s_log_draws_its_own_obstacles_and_lidar_height(go1_log) -> None:
    """Heights come from the robot: 1 m obstacles, and the scan from the trunk-mounted LiDAR at the
    height it scanned from (the trunk's at the scan's step plus the mounting height)."""
    spec, result, messages = go1_log
    (_, scene), *_ = messages["/scene"]
    heights = {c["size"]["z"] for c in scene["entities"][0]["cylinders"][: len(OBSTACLES)]}
    assert heights == {OBSTACLE_HEIGHT}
    z = [
        np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 5)[:, 2]
        for _, cloud in messages["/lidar/points"]
    ]
    scanned = scan_steps(spec, len(result.poses))
    expected = np.broadcast_to((result.qpos[scanned, 2] + LIDAR_MOUNT_Z)[:, None], np.shape(z))
    np.testing.assert_allclose(np.array(z), expected, rtol=1e-6)
    assert np.min(z) > 0.3 and np.ptp(z) > 0.002  # above the disc's 0.15 m, and bobbing with the gait


@pytest.fixture(scope="module")
def go1_log(tmp_path_factory):
    """A 1 s Go1 episode and its log's messages by topic."""
    pytest.importorskip("mcap", reason="the log's extra: pip install -e '.[log]'")
    if importlib.util.find_spec("mujoco_playground") is None:  # located, never imported (sim.robots.go1)
        pytest.skip("the Go1 model: pip install --no-deps playground==0.2.0")
    spec = EpisodeSpec(OBSTACLES, policy="go1", planner="NVE", start=(-2.5, 0.0, 0.0), timeout=1.0)
    result = run_episode(spec)
    return spec, result, read(write_log(spec, result, tmp_path_factory.mktemp("go1") / "go1.mcap"))


def test_the_go1s_log_carries_its_joints_every_step(go1_log) -> None:
    spec, result, messages = go1_log
    steps = len(result.poses)
    assert {t: len(messages[t]) for t in ROBOT_TOPICS} == {
        "/robot/model": 1,
        "/robot/tf": steps,
        "/robot/joints": steps,
    }
    names = [f"{leg}_{part}_joint" for leg in LEGS for part in ("hip", "thigh", "calf")]  # qpos order
    for k, (ns, joints) in enumerate(messages["/robot/joints"]):
        assert ns == round(k * spec.control_period * 1e9) and joints["step"] == k
        assert list(joints["position"]) == names
        np.testing.assert_array_equal(list(joints["position"].values()), result.qpos[k, 7:])
        assert joints["trunk_height"] == result.qpos[k, 2]
    swing = np.ptp([list(m["position"].values()) for _, m in messages["/robot/joints"]], axis=0)
    assert (swing.reshape(4, 3)[:, 1:] > 0.1).all()  # every hip and knee swings in the trot


def compose(chain: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """The world position (3,) and rotation matrix (3, 3) at the end of a chain of FrameTransforms."""
    position, rotation = np.zeros(3), np.eye(3)
    for transform in chain:
        t, q = transform["translation"], transform["rotation"]
        x, y, z, w = q["x"], q["y"], q["z"], q["w"]
        local = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])  # fmt: skip
        position = position + rotation @ np.array([t["x"], t["y"], t["z"]])
        rotation = rotation @ local
    return position, rotation


def test_the_go1s_links_in_the_log_are_where_its_kinematics_put_them(go1_log) -> None:
    """Foxglove's tree: world -> trunk -> hip -> thigh -> calf; the foot at the end of each chain is
    where MuJoCo's kinematics of the recorded qpos puts it, and every link's geoms ride its frame."""
    spec, result, messages = go1_log
    (_, model), *_ = messages["/robot/model"]
    frames = {e["frame_id"] for e in model["entities"]}
    assert frames == {"trunk", *(f"{leg}_{part}" for leg in LEGS for part in ("hip", "thigh", "calf"))}
    assert all(e["frame_locked"] for e in model["entities"])
    assert sum(len(e["spheres"]) + len(e["cylinders"]) for e in model["entities"]) >= 30
    scene = Go1Scene.build(POLICIES["go1"].arena(spec))
    foot_offset = scene.model.site_pos[scene.foot_sites[0]]  # the foot site in its calf's frame
    for k in (0, len(result.poses) // 2, len(result.poses) - 1):
        _, message = messages["/robot/tf"][k]
        by_child = {t["child_frame_id"]: t for t in message["transforms"]}
        assert by_child["trunk"]["parent_frame_id"] == "world"
        place(scene, result, k)
        for leg, site in zip(LEGS, scene.foot_sites, strict=True):
            chain = [by_child[name] for name in ("trunk", f"{leg}_hip", f"{leg}_thigh", f"{leg}_calf")]
            assert [t["parent_frame_id"] for t in chain[1:]] == ["trunk", f"{leg}_hip", f"{leg}_thigh"]
            position, rotation = compose(chain)
            np.testing.assert_allclose(
                position + rotation @ foot_offset, scene.data.site_xpos[site], atol=1e-9
            )


def test_a_filter_without_records_logs_no_filter_topic(tmp_path) -> None:
    pytest.importorskip("mcap", reason="the log's extra: pip install -e '.[log]'")
    spec = blocked_spec("cbf")
    result = run_episode(spec)
    messages = read(write_log(spec, result, tmp_path / "episode.mcap"))
    assert "/filter" not in messages and len(messages["/control"]) == len(result.poses)


def test_a_result_whose_fields_disagree_is_refused(oracle, tmp_path) -> None:
    pytest.importorskip("mcap", reason="the log's extra: pip install -e '.[log]'")
    from dataclasses import replace

    spec, result = oracle
    with pytest.raises(ValueError, match="150 steps of result.poses.*'applied': 149"):
        write_log(spec, replace(result, applied=result.applied[:-1]), tmp_path / "bad.mcap")
    assert not list(tmp_path.iterdir())


def test_without_mcap_the_error_names_the_pip_command(oracle, tmp_path, monkeypatch) -> None:
    spec, result = oracle
    monkeypatch.setitem(sys.modules, "mcap.writer", None)  # as if the package were not installed
    with pytest.raises(ImportError, match=r"pip install -e '\.\[log\]'"):
        write_log(spec, result, tmp_path / "episode.mcap")
