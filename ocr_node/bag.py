"""``python -m ocr_node.bag``: a robot's ROS 2 bag through the safety node, and where it would have acted.

::

    python -m ocr_node.bag run.bag --model artifacts/export/ocr_vn.onnx --profile go1 \\
        --scan /scan --pose /odom --nominal /cmd_vel --out artifacts/bag/run

The bag (rosbag2 in MCAP or SQLite storage, or rosbag1) is read with ``rosbags``, pure Python with
no ROS install (the ``bag`` extra). Its scans (``sensor_msgs/msg/LaserScan``, any layout: the
``ocr_vn.runtime.ScanAdapter`` maps them to the model's rays), poses (``nav_msgs/msg/Odometry``,
``geometry_msgs/msg/PoseStamped`` or ``PoseWithCovarianceStamped``: x, y and the yaw) and nominal
twists (``geometry_msgs/msg/TwistStamped``, or ``Twist``, stamped by the bag's receive time) become
the node's own messages in an LCM event log, stamped with the messages' header times, which
``ocr_node.replay`` feeds through the node: the filter runs exactly as ``python -m ocr_node`` runs
it, fail-safes included. Within one stamp the scan and the nominal come before the pose, which is
what steps the node, as a robot's drivers and its planner would deliver them.

``--out`` receives:

- ``inputs.lcmlog``: the converted inputs (``python -m ocr_node.replay`` replays it);
- ``filtered/``: a rosbag2 (MCAP) of ``/cmd_vel_safe`` (``geometry_msgs/msg/TwistStamped``, the
  safe twist of every step) and ``/ocr/status`` (``std_msgs/msg/String``, the step's status as
  JSON: active, stopped, faults and their reason, V, delta, the bound, the slack); open it beside
  the input bag in Foxglove, or play both with ``ros2 bag play``;
- ``report.md`` and ``report.png``: V against delta, the nominal against the safe twist with each
  intervention, and the figures a collision monitor's bag replays report (``ocr_node.replay``:
  interventions per minute, time from an obstacle in view to a stop, stops with no obstacle in
  view, fail-safe stops by reason).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import lcm
import numpy as np

from ocr_node.link import pose_message, scan_message, twist_message
from ocr_node.loop import Channels
from ocr_node.ocr_lcm import status_t
from ocr_node.replay import Outputs, ReplayFigures, read_scans, replay_figures, replay_log
from ocr_vn.runtime import OUTSIDE, ScanAdapter, ScanLayout
from ocr_vn.spec import LidarSpec
from ocr_vn.utils import atomic_write_text

INSTALL_HINT = "pip install -e '.[bag]' (or: pip install rosbags)"
SCAN_TYPES = ("sensor_msgs/msg/LaserScan",)
POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
)
TWIST_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist")
SAFE_TOPIC, STATUS_TOPIC = "/cmd_vel_safe", "/ocr/status"
# within one stamp: the scan, then the nominal, then the pose that steps the node
ORDER = {"scan": 0, "nominal": 1, "pose": 2}


@dataclass(frozen=True)
class Topics:
    """The input topics of a bag."""

    scan: str = "/scan"
    pose: str = "/odom"
    nominal: str = "/cmd_vel"


@dataclass
class Conversion:
    """What ``convert`` wrote: message counts, the scan layouts met and their unseen model rays."""

    scans: int
    poses: int
    nominals: int
    layouts: dict[ScanLayout, int]
    faulty_readings: int
    start: int  # us, the first stamp
    end: int  # us, the last stamp


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError as err:
        raise ImportError(f"reading a ROS bag needs the rosbags package: {INSTALL_HINT}") from err
    return AnyReader, Writer, StoragePlugin, Stores, get_typestore


def _stamp(header) -> int:
    """A ``std_msgs/Header``'s stamp in microseconds."""
    return int(header.stamp.sec) * 1_000_000 + int(header.stamp.nanosec) // 1000


def _yaw(q) -> float:
    """The yaw (rad) of a ``geometry_msgs/Quaternion``."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose(message, msgtype: str) -> tuple[float, float, float]:
    pose = message.pose.pose if msgtype != "geometry_msgs/msg/PoseStamped" else message.pose
    return float(pose.position.x), float(pose.position.y), _yaw(pose.orientation)


def _connections(reader, topics: Topics) -> dict[str, object]:
    """The reader's connection of each input topic; a ValueError names what is missing or unknown."""
    available = {c.topic: c.msgtype for c in reader.connections}
    wanted = {"scan": (topics.scan, SCAN_TYPES), "pose": (topics.pose, POSE_TYPES)}
    wanted["nominal"] = (topics.nominal, TWIST_TYPES)
    missing = [f"--{kind} {topic}" for kind, (topic, _) in wanted.items() if topic not in available]
    if missing:
        listed = ", ".join(f"{t} ({m})" for t, m in sorted(available.items())) or "none"
        raise ValueError(f"the bag has no topic for {', '.join(missing)}; its topics: {listed}")
    for kind, (topic, types) in wanted.items():
        if available[topic] not in types:
            raise ValueError(
                f"--{kind} {topic} carries {available[topic]}; expected one of {', '.join(types)}"
            )
    by_topic = {c.topic: c for c in reader.connections}
    return {kind: by_topic[topic] for kind, (topic, _) in wanted.items()}


def convert(
    bag: Path,
    topics: Topics,
    lidar: LidarSpec,
    log: Path,
    channels: Channels | None = None,
    outside: str = "max_range",
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Conversion:
    """Writes the bag's scans, poses and nominal twists as the node's messages to the LCM event
    log ``log``, in stamp order (the scan, the nominal, then the pose within one stamp).

    Args:
        bag: the bag (a rosbag2 folder or a rosbag1 file).
        topics: the input topics.
        lidar: the model's layout, which every scan is adapted to (``ScanAdapter``).
        outside: what model rays outside the real field of view read (``ocr_vn.runtime.OUTSIDE``).
        offset: the real LiDAR's pose in the robot's frame (x m, y m, yaw rad).

    Raises:
        ValueError: a missing topic or an unexpected type (naming it), or a bag with no message.
    """
    AnyReader, *_ = _rosbags()
    channels = channels or Channels()
    events: list[tuple[int, int, str, bytes]] = []
    adapters: dict[ScanLayout, ScanAdapter] = {}
    layouts: Counter[ScanLayout] = Counter()
    faulty = 0
    with AnyReader([Path(bag)]) as reader:
        connections = _connections(reader, topics)
        kinds = {id(c): kind for kind, c in connections.items()}
        for connection, timestamp, raw in reader.messages(connections=list(connections.values())):
            kind = kinds[id(connection)]
            message = reader.deserialize(raw, connection.msgtype)
            if kind == "scan":
                layout = ScanLayout(
                    float(message.angle_min), float(message.angle_increment), len(message.ranges),
                    float(message.range_min), float(message.range_max), offset,
                )  # fmt: skip
                adapter = adapters.get(layout)
                if adapter is None:
                    adapter = adapters[layout] = ScanAdapter(layout, lidar, outside)
                layouts[layout] += 1
                ranges = adapter(np.asarray(message.ranges, dtype=np.float64))
                faulty += adapter.faults
                utime = _stamp(message.header)
                events.append(
                    (utime, ORDER[kind], channels.scan, scan_message(utime, ranges, lidar).encode())
                )
            elif kind == "pose":
                utime = _stamp(message.header)
                pose = np.array(_pose(message, connection.msgtype))
                events.append((utime, ORDER[kind], channels.pose, pose_message(utime, pose).encode()))
            else:
                stamped = connection.msgtype == "geometry_msgs/msg/TwistStamped"
                twist = message.twist if stamped else message
                utime = _stamp(message.header) if stamped else timestamp // 1000
                nominal = np.array([twist.linear.x, twist.angular.z], dtype=np.float64)
                events.append((utime, ORDER[kind], channels.nominal, twist_message(utime, nominal).encode()))
    if not events:
        raise ValueError(f"{bag} holds no message on {topics.scan}, {topics.pose} or {topics.nominal}")
    events.sort(key=lambda e: (e[0], e[1]))
    out = lcm.EventLog(str(log), "w", overwrite=True)
    for utime, _, channel, data in events:
        out.write_event(utime, channel, data)
    out.close()
    counts = Counter(channel for _, _, channel, _ in events)
    return Conversion(
        counts[channels.scan], counts[channels.pose], counts[channels.nominal], dict(layouts), faulty,
        events[0][0], events[-1][0],
    )  # fmt: skip


def status_json(status: status_t) -> str:
    """A step's status as a JSON object (the fields a reader of ``/ocr/status`` plots)."""
    return json.dumps(
        {
            "active": bool(status.active),
            "stopped": bool(status.stopped),
            "faults": int(status.faults),
            "reason": status.reason,
            "value": float(status.value),
            "delta": float(status.delta),
            "bound": [float(b) for b in status.bound],
            "slack": float(status.slack),
            "nominal": [float(n) for n in status.nominal],
            "blocked": bool(status.blocked),
            "turn": int(status.turn),
            "faulty_rays": int(status.faulty_rays),
        }  # fmt: skip
    )


def write_outputs(outputs: Outputs, folder: Path) -> Path:
    """The node's safe twists and statuses as a rosbag2 (MCAP) at ``folder``, written into a
    temporary sibling and renamed, so a half-written bag never looks whole."""
    _, Writer, StoragePlugin, Stores, get_typestore = _rosbags()
    store = get_typestore(Stores.ROS2_HUMBLE)
    Twist, Vector3 = store.types["geometry_msgs/msg/TwistStamped"], store.types["geometry_msgs/msg/Vector3"]
    Inner, Header = store.types["geometry_msgs/msg/Twist"], store.types["std_msgs/msg/Header"]
    Time, String = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/String"]
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}.tmp")
    for stale in (tmp, folder):
        if stale.exists():
            _remove_bag(stale)
    with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        safe = writer.add_connection(SAFE_TOPIC, Twist.__msgtype__, typestore=store)
        status = writer.add_connection(STATUS_TOPIC, String.__msgtype__, typestore=store)
        for twist, state in zip(outputs.twists, outputs.statuses, strict=True):
            nanoseconds = twist.utime * 1000
            header = Header(
                stamp=Time(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9), frame_id="base_link"
            )
            message = Twist(
                header=header,
                twist=Inner(
                    linear=Vector3(x=twist.v, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=twist.w)
                ),
            )
            writer.write(safe, nanoseconds, store.serialize_cdr(message, Twist.__msgtype__))
            writer.write(
                status, nanoseconds, store.serialize_cdr(String(data=status_json(state)), String.__msgtype__)
            )
    tmp.rename(folder)
    return folder


def _remove_bag(folder: Path) -> None:
    """Removes a bag folder this tool wrote (its metadata and storage files only)."""
    for path in folder.iterdir():
        path.unlink()
    folder.rmdir()


def interventions_per_minute(outputs: Outputs) -> float:
    """Intervention onsets (a step active after one that was not) per minute of the node's steps."""
    active = np.array([s.active for s in outputs.statuses], dtype=bool)
    if active.size < 2:
        return 0.0
    onsets = int(active[0]) + int(np.sum(active[1:] & ~active[:-1]))
    minutes = (outputs.twists[-1].utime - outputs.twists[0].utime) * 1e-6 / 60
    return onsets / minutes if minutes > 0 else float("nan")


def plot_report(outputs: Outputs, path: Path) -> Path:
    """V against delta, and the nominal against the safe v and w over time, interventions shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = outputs.twists[0].utime
    t = np.array([s.utime - t0 for s in outputs.statuses]) * 1e-6
    active = np.array([s.active for s in outputs.statuses], dtype=bool)
    stopped = np.array([s.stopped for s in outputs.statuses], dtype=bool)
    figure, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, constrained_layout=True)
    queried = ~stopped
    axes[0].plot(
        t[queried],
        [s.value for s, q in zip(outputs.statuses, queried, strict=True) if q],
        ".",
        ms=2,
        label="V",
    )
    axes[0].plot(t, [s.delta for s in outputs.statuses], "k--", lw=1, label="delta")
    axes[0].set_ylabel("m")
    for axis, index, unit in ((axes[1], 0, "v (m/s)"), (axes[2], 1, "w (rad/s)")):
        axis.plot(t, [s.nominal[index] for s in outputs.statuses], color="tab:green", lw=1, label="nominal")
        safe = [(tw.v, tw.w)[index] for tw in outputs.twists]
        axis.plot(t, safe, color="tab:red", lw=1, label="safe")
        axis.set_ylabel(unit)
    for axis in axes:
        axis.fill_between(
            t,
            0,
            1,
            where=active,
            color="tab:red",
            alpha=0.12,
            transform=axis.get_xaxis_transform(),
            label="_",
        )
        axis.fill_between(
            t, 0, 1, where=stopped, color="k", alpha=0.12, transform=axis.get_xaxis_transform(), label="_"
        )
        axis.legend(loc="upper right", fontsize=8)
    axes[0].set_title("the filter over the bag (red: intervening, grey: a fail-safe stop)")
    axes[-1].set_xlabel("s from the first step")
    path = Path(path)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _times(values: list[float]) -> str:
    met = [v for v in values if not math.isnan(v)]
    unmet = len(values) - len(met)
    if not values:
        return "no event"
    text = f"{len(met)} of {len(values)}" + (
        f", median {np.median(met):.2f} s, max {max(met):.2f} s" if met else ""
    )
    return text + (f" ({unmet} never)" if unmet else "")


def write_report(
    bag: Path, conversion: Conversion, outputs: Outputs, figures: ReplayFigures, folder: Path, near: float
) -> Path:
    """``report.md`` (and its figure ``report.png``) of one bag's replay."""
    folder = Path(folder)
    plot_report(outputs, folder / "report.png")
    layouts = "; ".join(
        f"{layout.count} rays from {layout.angle_min:.3f} rad by {layout.angle_increment:.5f} rad, "
        f"{layout.range_min:g}-{layout.range_max:g} m ({count} scans)"
        for layout, count in conversion.layouts.items()
    )
    active = sum(s.active for s in outputs.statuses)
    fail_safe = ", ".join(f"{reason}: {count}" for reason, count in figures.fail_safe_stops.items())
    lines = [
        f"# {bag.name} through the safety node",
        "",
        f"{figures.steps} steps over {(conversion.end - conversion.start) * 1e-6:.1f} s from "
        f"{conversion.scans} scans, {conversion.poses} poses and {conversion.nominals} nominal twists. "
        f"Scans: {layouts}; readings read as faults: {conversion.faulty_readings}.",
        "",
        "| figure | value |",
        "| --- | --- |",
        f"| steps intervening | {active} of {figures.steps} |",
        f"| interventions per minute | {interventions_per_minute(outputs):.2f} |",
        f"| time from an obstacle within {near:g} m ahead to a stop | {_times(figures.time_to_stop)} |",
        f"| time from it to an intervention | {_times(figures.time_to_intervene)} |",
        f"| time from its clearance to the nominal again | {_times(figures.time_to_resume)} |",
        f"| stops with no obstacle in view | {figures.false_stops} |",
        f"| fail-safe stops | {fail_safe or 'none'} |",
        "",
        "![the filter over the bag](report.png)",
        "",
    ]
    return atomic_write_text(folder / "report.md", "\n".join(lines))


def main(argv: list[str] | None = None) -> None:
    from ocr_node.__main__ import add_node_arguments, node_of

    parser = argparse.ArgumentParser(
        prog="python -m ocr_node.bag",
        description="Replays a ROS bag's scans, poses and nominal twists through the safety node; writes "
        "the safe twists as a bag and a report of where the filter acted.",
        epilog="example: python -m ocr_node.bag run_2024_05_01 --profile go1 --scan /scan --pose /odom "
        "--nominal /cmd_vel --out artifacts/bag/run",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("bag", type=Path, help="a rosbag2 folder (MCAP or SQLite) or a rosbag1 file")
    parser.add_argument("--scan", default=Topics.scan, help="sensor_msgs/msg/LaserScan topic")
    parser.add_argument(
        "--pose", default=Topics.pose, help="Odometry, PoseStamped or PoseWithCovarianceStamped topic"
    )
    parser.add_argument("--nominal", default=Topics.nominal, help="TwistStamped or Twist topic")
    parser.add_argument("--out", type=Path, help="output folder (default: <bag>_ocr beside the bag)")
    parser.add_argument(
        "--outside",
        choices=OUTSIDE,
        default="max_range",
        help="what model rays outside the LiDAR's field of view read",
    )
    parser.add_argument(
        "--lidar-offset", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "YAW"),
        help="the LiDAR's pose in the robot's frame (m, m, rad)",
    )  # fmt: skip
    parser.add_argument(
        "--near", type=float, default=2.0, help="m: a reading under it ahead is an obstacle in view"
    )
    parser.add_argument("--stop-speed", type=float, default=0.05, help="m/s: at most this is a stop")
    add_node_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if not args.bag.exists():
        parser.error(f"no bag at {args.bag}")
    node, channels = node_of(args)
    out = args.out or args.bag.with_name(f"{args.bag.name}_ocr")
    out.mkdir(parents=True, exist_ok=True)
    topics = Topics(args.scan, args.pose, args.nominal)
    try:
        conversion = convert(
            args.bag,
            topics,
            node.lidar,
            out / "inputs.lcmlog",
            channels,
            args.outside,
            tuple(args.lidar_offset),
        )
        outputs = replay_log(out / "inputs.lcmlog", node, channels)
    except (ImportError, ValueError) as err:
        parser.exit(1, f"ocr_node.bag: {err}\n")
    if not outputs.twists:
        parser.exit(
            1, f"ocr_node.bag: no step was taken: the bag's {args.pose} gave the node no pose to step on\n"
        )
    figures = replay_figures(
        read_scans(out / "inputs.lcmlog", channels.scan), outputs, args.near, stop_speed=args.stop_speed
    )
    write_outputs(outputs, out / "filtered")
    report = write_report(args.bag, conversion, outputs, figures, out, args.near)
    print(f"{figures.steps} steps; {sum(s.active for s in outputs.statuses)} intervening")
    print(f"  safe twists and statuses: {out / 'filtered'} ({SAFE_TOPIC}, {STATUS_TOPIC})")
    print(f"  report: {report}")


if __name__ == "__main__":
    sys.exit(main())
