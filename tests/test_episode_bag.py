"""The episode bag (sim.viz.bag): a real episode written as a rosbag2 folder and read back with rosbags."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ocr_vn.runtime import FilterRecord
from ocr_vn.spec import LidarSpec
from sim.episode import run_episode, scan_interval, scan_steps
from sim.types import EpisodeResult, EpisodeSpec
from sim.viz import bag
from sim.viz.bag import TOPICS, write_bag

pytest.importorskip("rosbags", reason="the bag's extra: pip install -e '.[bag]'")

OBSTACLES = np.array([[0.0, 0.0, 0.8]])


@pytest.fixture(scope="module")
def episode() -> tuple[EpisodeSpec, EpisodeResult]:
    """NVE at an obstacle behind the CBF (no model needed): 100 steps, 20 scans, the filter active,
    the robot turning (so a quaternion of the wrong angle, or a twist's w in the wrong place, shows)."""
    spec = EpisodeSpec(OBSTACLES, planner="NVE", filter="cbf", start=(-1.6, 0.3, 0.5), timeout=2.0)
    result = run_episode(spec)
    assert len(result.poses) == 100 and result.active.any() and not result.records
    assert np.ptp(result.poses[:, 2]) > 0.3 and np.abs(result.applied[:, 1]).max() > 0.1
    assert not np.array_equal(result.nominal, result.applied)  # so the two twist topics can differ
    return spec, result


def read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """The bag's topic -> message type, and every message by topic: (bag time ns, deserialized)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        messages: dict[str, list[tuple[int, object]]] = {}
        for connection, timestamp, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype))
            )
    return types, messages


def stamp(message: object) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def twists(messages: list[tuple[int, object]]) -> np.ndarray:
    return np.array([[m.twist.linear.x, m.twist.angular.z] for _, m in messages])


def test_the_bag_reads_back_with_every_step_and_the_same_numbers(episode, tmp_path) -> None:
    spec, result = episode
    path = write_bag(spec, result, tmp_path / "bags" / "episode")
    assert [p.name for p in path.parent.iterdir()] == ["episode"]  # no temporary left behind
    assert sorted(p.name for p in path.iterdir()) == ["episode.mcap", "metadata.yaml"]
    types, messages = read(path)
    assert types == TOPICS
    steps = len(result.poses)
    scans = np.flatnonzero(scan_steps(spec, steps) == np.arange(steps))
    assert scan_interval(spec) == 5 and len(scans) == 20
    assert {topic: len(m) for topic, m in messages.items()} == {
        "/scan": 20, "/odom": steps, "/cmd_vel": steps, "/cmd_vel_safe": steps, "/ocr/status": steps,
        "/tf": steps,
    }  # fmt: skip
    times = [k * 20_000_000 for k in range(steps)]  # k * control_period, exactly, in ns
    for topic in TOPICS:
        expected = [times[k] for k in scans] if topic == "/scan" else times
        assert [t for t, _ in messages[topic]] == expected, topic
        if topic not in ("/ocr/status", "/tf"):
            assert [stamp(m) for _, m in messages[topic]] == expected, topic

    lidar = LidarSpec()
    for (_, scan), k in zip(messages["/scan"], scans, strict=True):
        assert scan.header.frame_id == "base_link" and scan.ranges.dtype == np.float32
        np.testing.assert_array_equal(scan.ranges, result.scans[k].astype(np.float32))
        assert scan.angle_min == np.float32(-math.pi) and scan.angle_max == np.float32(lidar.bearings()[-1])
        assert scan.angle_increment == np.float32(2 * math.pi / 100) and scan.time_increment == 0.0
        assert scan.scan_time == np.float32(spec.scan_period)
        assert (scan.range_min, scan.range_max) == (np.float32(0.2), np.float32(10.0))
    # the angles span the bearings: angle_min + (n - 1) * increment is angle_max
    assert math.isclose(scan.angle_min + 99 * scan.angle_increment, scan.angle_max, abs_tol=1e-5)

    odom = [m for _, m in messages["/odom"]]
    assert {(m.header.frame_id, m.child_frame_id) for m in odom} == {("odom", "base_link")}
    positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in odom])
    np.testing.assert_array_equal(positions, result.poses[:, :2])
    yaws = [2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in odom]
    np.testing.assert_allclose(yaws, result.poses[:, 2], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(
        [[m.pose.pose.orientation.x, m.pose.pose.orientation.y] for m in odom], np.zeros((steps, 2))
    )
    odom_twists = np.array([[m.twist.twist.linear.x, m.twist.twist.angular.z] for m in odom])
    np.testing.assert_array_equal(odom_twists, np.vstack([np.zeros((1, 2)), result.applied[:-1]]))

    np.testing.assert_array_equal(twists(messages["/cmd_vel"]), result.nominal)
    np.testing.assert_array_equal(twists(messages["/cmd_vel_safe"]), result.applied)
    for topic in ("/cmd_vel", "/cmd_vel_safe"):
        assert {m.header.frame_id for _, m in messages[topic]} == {"base_link"}
        assert all(
            (m.twist.linear.y, m.twist.linear.z, m.twist.angular.x, m.twist.angular.y) == (0, 0, 0, 0)
            for _, m in messages[topic]
        )

    statuses = [json.loads(m.data) for _, m in messages["/ocr/status"]]
    assert statuses == [
        {"step": k, "t": k * spec.control_period, "active": bool(a)} for k, a in enumerate(result.active)
    ]

    for (_, tf), pose in zip(messages["/tf"], result.poses, strict=True):
        (transform,) = tf.transforms
        assert (transform.header.frame_id, transform.child_frame_id) == ("odom", "base_link")
        assert (transform.transform.translation.x, transform.transform.translation.y) == (pose[0], pose[1])
        rotation = transform.transform.rotation
        assert math.isclose(2 * math.atan2(rotation.z, rotation.w), pose[2], abs_tol=1e-12)


def test_the_metadata_describes_the_episode(episode, tmp_path) -> None:
    import yaml

    spec, result = episode
    path = write_bag(spec, result, tmp_path / "episode")
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"], info["relative_file_paths"]) == (
        9, "mcap", ["episode.mcap"],
    )  # fmt: skip
    assert info["message_count"] == 20 + 5 * len(result.poses)
    custom = info["custom_data"]
    assert custom["outcome"] == result.outcome and custom["filter"] == "cbf" and custom["planner"] == "NVE"
    np.testing.assert_array_equal(json.loads(custom["obstacles"]), OBSTACLES)
    assert json.loads(custom["start"]) == [-1.6, 0.3, 0.5]
    assert float(custom["control_period"]) == spec.control_period
    assert float(custom["duration"]) == result.duration and json.loads(custom["delta"]) is None
    mcap = pytest.importorskip("mcap.reader", reason="the log's extra: pip install -e '.[log]'")
    with open(path / "episode.mcap", "rb") as stream:
        (record,) = mcap.make_reader(stream).iter_metadata()  # what Foxglove shows of the bag
    assert record.name == "rosbag2"
    assert yaml.safe_load(record.metadata["serialized_metadata"])["custom_data"] == custom


def test_filter_records_reach_the_status_topic(episode, tmp_path) -> None:
    spec, result = episode
    steps = len(result.poses)
    records = [
        FilterRecord(
            value=0.01 * k, delta=0.05, bound=np.array([0.1, 0.2 + k]), active=k % 3 == 0, slack=k / 7,
            faulty_rays=k % 4, bound_clipped=k % 5 == 0, turn=(-1, 0, 1)[k % 3], blocked=k > 90,
            grad=np.array([k, -k, 0.5]),
        )
        for k in range(steps)
    ]  # fmt: skip
    _, messages = read(write_bag(spec, replace(result, records=records), tmp_path / "episode"))
    statuses = [json.loads(m.data) for _, m in messages["/ocr/status"]]
    for k, (got, record) in enumerate(zip(statuses, records, strict=True)):
        assert got == {
            "step": k, "t": k * spec.control_period, "active": record.active, "value": record.value,
            "delta": 0.05, "bound": [0.1, 0.2 + k], "slack": record.slack, "faulty_rays": record.faulty_rays,
            "bound_clipped": record.bound_clipped, "turn": record.turn, "blocked": record.blocked,
            "gradient": [k, -k, 0.5],
        }  # fmt: skip


def test_an_offset_lidar_scans_in_its_own_frame(episode, tmp_path) -> None:
    spec, result = episode
    lidar = LidarSpec(mounting_offset=(0.15, -0.05))
    _, messages = read(write_bag(spec, result, tmp_path / "episode", lidar))
    assert {m.header.frame_id for _, m in messages["/scan"]} == {"laser"}
    for _, tf in messages["/tf"]:
        _, mount = tf.transforms
        assert (mount.header.frame_id, mount.child_frame_id) == ("base_link", "laser")
        offset = mount.transform.translation
        assert (offset.x, offset.y, offset.z) == (0.15, -0.05, 0.0) and mount.transform.rotation.w == 1.0
    with pytest.raises(ValueError, match=r"result.scans must be \(T, 64\).*got \(100, 100\)"):
        write_bag(spec, result, tmp_path / "other", LidarSpec(num_rays=64))
    assert not (tmp_path / "other").exists()


def test_an_existing_folder_is_refused_unless_overwrite(episode, tmp_path) -> None:
    spec, result = episode
    path = tmp_path / "episode"
    path.mkdir()
    (path / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_bag(spec, result, path)
    assert [p.name for p in path.iterdir()] == ["keep.txt"]
    write_bag(spec, result, path, overwrite=True)
    assert sorted(p.name for p in path.iterdir()) == ["episode.mcap", "metadata.yaml"]
    assert [p.name for p in tmp_path.iterdir()] == ["episode"]  # the old folder and the staging are gone
    assert len(read(path)[1]["/odom"]) == len(result.poses)


def test_a_failed_write_leaves_no_bag(episode, tmp_path, monkeypatch) -> None:
    spec, result = episode

    def fail(self, data: str) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(bag._Messages, "string", fail)  # step 0's fifth message
    with pytest.raises(RuntimeError, match="disk full"):
        write_bag(spec, result, tmp_path / "episode")
    assert list(tmp_path.iterdir()) == []


def test_without_rosbags_the_error_names_the_install(episode, tmp_path, monkeypatch) -> None:
    spec, result = episode
    for name in ("rosbags", "rosbags.rosbag2", "rosbags.typesys"):
        monkeypatch.setitem(sys.modules, name, None)  # an import of a None entry raises ImportError
    with pytest.raises(ImportError, match=r"pip install -e '\.\[bag\]'"):
        write_bag(spec, result, tmp_path / "episode")
    assert list(tmp_path.iterdir()) == []
