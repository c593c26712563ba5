"""``python -m ocr_node.bag``: ROS 2 bags written by real episodes and by hand through the node.

The bags are real rosbag2 folders (``rosbags``' writer, MCAP storage, standard message types):
an OCR episode's own bag (``sim.viz.bag``) replays to the episode's safe twists; a LiDAR of 360
rays over 270 degrees is adapted to the model's rays; a bag without a topic is refused by name;
a gap in the scans engages the node's fail-safe, as on LCM.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ocr_node.bag import Topics, convert, main
from ocr_node.loop import Channels
from ocr_node.node import SafetyNode
from ocr_node.ocr_lcm import status_t
from ocr_node.replay import replay_log
from ocr_vn.runtime import ValueFunction
from ocr_vn.spec import LidarSpec
from sim.episode import run_episode
from sim.types import EpisodeSpec
from sim.viz.bag import write_bag

PILLAR = np.array([[0.0, 0.0, 0.8]])
STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types
PERIOD = 0.02  # s, the node's default control period


@pytest.fixture(scope="module")
def value_function(smoke_model: Path) -> ValueFunction:
    return ValueFunction.load(smoke_model)


def _header(ns: int, frame: str = "base_link"):
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _twist(ns: int, v: float, w: float):
    vector = T["geometry_msgs/msg/Vector3"]
    inner = T["geometry_msgs/msg/Twist"](linear=vector(x=v, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=w))
    return T["geometry_msgs/msg/TwistStamped"](header=_header(ns), twist=inner)


def _pose(ns: int, x: float, y: float, yaw: float):
    point = T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0)
    quaternion = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    pose = T["geometry_msgs/msg/Pose"](position=point, orientation=quaternion)
    return T["geometry_msgs/msg/PoseStamped"](header=_header(ns, "odom"), pose=pose)


def _scan(ns: int, ranges: np.ndarray, angle_min: float, increment: float):
    return T["sensor_msgs/msg/LaserScan"](
        header=_header(ns, "laser"), angle_min=angle_min, angle_max=angle_min + increment * (len(ranges) - 1),
        angle_increment=increment, time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=8.0,
        ranges=np.asarray(ranges, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32),
    )  # fmt: skip


def drive_bag(
    folder: Path,
    seconds: float,
    scan_gap: tuple[float, float] | None = None,
    topics=None,
    storage: StoragePlugin = StoragePlugin.MCAP,
) -> Path:
    """A robot driving along +x at 0.5 m/s towards a wall 3 m ahead: poses and nominal twists at
    50 Hz, a 360-ray, 270-degree scan at 10 Hz (none inside ``scan_gap`` s); ``topics`` limits the
    topics written."""
    angle_min, increment = -3 * math.pi / 4, (3 * math.pi / 2) / 359
    angles = angle_min + increment * np.arange(360)
    written = topics or ("/scan", "/odom", "/cmd_vel")
    with Writer(folder, version=9, storage_plugin=storage) as writer:
        kinds = {
            "/scan": "sensor_msgs/msg/LaserScan",
            "/odom": "geometry_msgs/msg/PoseStamped",
            "/cmd_vel": "geometry_msgs/msg/TwistStamped",
        }
        connections = {t: writer.add_connection(t, kinds[t], typestore=STORE) for t in written}
        for k in range(round(seconds / PERIOD)):
            ns, x = round(k * PERIOD * 1e9), 0.5 * k * PERIOD
            t = k * PERIOD
            gap = scan_gap is not None and scan_gap[0] <= t < scan_gap[1]
            if "/scan" in connections and k % 5 == 0 and not gap:
                with np.errstate(divide="ignore"):
                    wall = np.where(np.cos(angles) > 0, (3.0 - x) / np.cos(angles), np.inf)
                ranges = np.where(wall <= 8.0, wall, np.inf)  # no return beyond range_max
                writer.write(
                    connections["/scan"],
                    ns,
                    STORE.serialize_cdr(_scan(ns, ranges, angle_min, increment), kinds["/scan"]),
                )
            for topic, message in (("/cmd_vel", _twist(ns, 0.5, 0.0)), ("/odom", _pose(ns, x, 0.0, 0.0))):
                if topic in connections:
                    writer.write(connections[topic], ns, STORE.serialize_cdr(message, kinds[topic]))
    return folder


def test_an_episodes_bag_replays_to_the_episodes_safe_twists(
    value_function: ValueFunction, tmp_path: Path
) -> None:
    """An OCR episode written as a bag, replayed through the node: every step's safe twist is the
    episode's applied twist (the same filter behind the node's conversions: float32 scans in the
    LaserScan, the pose history for x_r)."""
    spec = EpisodeSpec(PILLAR, planner="NVE", filter="ocr", start=(-4.0, 0.3, 0.2), timeout=4.0)
    result = run_episode(spec, value_function)
    assert result.active.any()  # the filter had decisions to make
    bag = write_bag(spec, result, tmp_path / "episode", value_function.spec.lidar)
    node = SafetyNode.from_model(value_function, spec.control_period)
    conversion = convert(bag, Topics(pose="/odom"), node.lidar, tmp_path / "inputs.lcmlog")
    assert (conversion.scans, conversion.poses, conversion.nominals) == (
        len(range(0, len(result.applied), 5)), len(result.applied), len(result.applied),
    )  # fmt: skip
    outputs = replay_log(tmp_path / "inputs.lcmlog", node)
    safe = np.array([(t.v, t.w) for t in outputs.twists])
    assert safe.shape == result.applied.shape
    np.testing.assert_allclose(safe, result.applied, rtol=0, atol=1e-6)
    assert [s.active for s in outputs.statuses] == result.active.tolist()


def test_a_270_degree_lidar_of_360_rays_runs_through_the_node_and_stops_at_the_wall(
    smoke_model: Path, tmp_path: Path, capsys
) -> None:
    bag = drive_bag(tmp_path / "drive", seconds=6.0)
    out = tmp_path / "out"
    main([str(bag), "--model", str(smoke_model), "--pose", "/odom", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "300 steps" in printed
    report = (out / "report.md").read_text()
    assert "360 rays from -2.356 rad" in report and (out / "report.png").stat().st_size > 10_000
    with AnyReader([out / "filtered"]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {
            "/cmd_vel_safe": "geometry_msgs/msg/TwistStamped",
            "/ocr/status": "std_msgs/msg/String",
        }
        statuses = [
            json.loads(reader.deserialize(raw, c.msgtype).data)
            for c, _, raw in reader.messages()
            if c.topic == "/ocr/status"
        ]
        safe = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == "/cmd_vel_safe"
        ]
    assert len(statuses) == len(safe) == 300
    assert not any(
        s["faults"] & status_t.SCAN_REJECTED for s in statuses
    )  # the adapted layout is the model's
    # driving at the wall, the filter takes over before the robot gets there
    assert any(s["active"] for s in statuses) and not statuses[0]["active"]
    first = next(i for i, s in enumerate(statuses) if s["active"])
    assert 3.0 - 0.5 * first * PERIOD > 0.3  # the robot (0.3 m radius) had not reached the wall
    assert min(m.twist.linear.x for m in safe[first:]) < 0.5


def test_a_bag_without_a_topic_is_refused_by_name(smoke_model: Path, tmp_path: Path, capsys) -> None:
    bag = drive_bag(tmp_path / "partial", seconds=0.5, topics=("/scan", "/cmd_vel"))
    with pytest.raises(SystemExit) as exit_:
        main([str(bag), "--model", str(smoke_model), "--pose", "/odom", "--out", str(tmp_path / "out")])
    assert exit_.value.code == 1
    error = capsys.readouterr().err
    assert "no topic for --pose /odom" in error and "/scan (sensor_msgs/msg/LaserScan)" in error


def test_a_topic_of_another_type_is_refused_by_name(smoke_model: Path, tmp_path: Path, capsys) -> None:
    bag = drive_bag(tmp_path / "drive", seconds=0.5)
    with pytest.raises(SystemExit):
        main(
            [
                str(bag),
                "--model",
                str(smoke_model),
                "--scan",
                "/odom",
                "--pose",
                "/odom",
                "--out",
                str(tmp_path / "o"),
            ]
        )
    assert (
        "--scan /odom carries geometry_msgs/msg/PoseStamped; expected one of sensor_msgs/msg/LaserScan"
        in (capsys.readouterr().err)
    )


def test_a_gap_in_the_scans_stops_the_robot_as_on_lcm(value_function: ValueFunction, tmp_path: Path) -> None:
    """No scan for 1 s: once the last one is older than the node's scan limit the robot is stopped
    (SCAN_STALE), and it drives again with the next scan."""
    bag = drive_bag(tmp_path / "gap", seconds=3.0, scan_gap=(1.0, 2.0))
    node = SafetyNode.from_model(value_function, PERIOD)
    convert(bag, Topics(pose="/odom"), node.lidar, tmp_path / "inputs.lcmlog", Channels())
    outputs = replay_log(tmp_path / "inputs.lcmlog", node)
    times = np.array([s.utime for s in outputs.statuses]) * 1e-6
    stale = np.array([bool(s.faults & status_t.SCAN_STALE) for s in outputs.statuses])
    limit = node.limits.scan
    last_scan = 0.9  # s, the last scan before the gap
    assert not stale[times < last_scan + limit - PERIOD].any()
    assert stale[(times > last_scan + limit + PERIOD) & (times < 2.0)].all()
    assert not stale[times >= 2.0 + PERIOD].any()
    assert all(t.v == 0.0 for t, s in zip(outputs.twists, stale, strict=True) if s)


def test_a_sqlite_bag_converts_as_the_same_mcap_bag(tmp_path: Path) -> None:
    """rosbag2's two storages hold the same drive: the node's inputs from each are byte for byte one log."""
    lidar = LidarSpec()
    logs = []
    for storage in (StoragePlugin.MCAP, StoragePlugin.SQLITE3):
        bag = drive_bag(tmp_path / storage.name, seconds=1.0, storage=storage)
        logs.append(tmp_path / f"{storage.name}.lcmlog")
        conversion = convert(bag, Topics(pose="/odom"), lidar, logs[-1])
        assert (conversion.scans, conversion.poses, conversion.nominals) == (10, 50, 50)
    assert logs[0].read_bytes() == logs[1].read_bytes()
