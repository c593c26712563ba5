"""A robot's bag through the filter, end to end: the figure and the figures of docs/robot.md's bag section.

A MuJoCo episode with no filter (the naive goal seeker NVE on the disc, a hard benchmark scene)
stands for a robot's own drive: it is written as a ROS 2 bag with a 270-degree LiDAR of 360 rays
mounted 0.15 m ahead of the centre (the episode's scene ray-cast from there, as a real sensor
would see it), then ``python -m ocr_node.bag`` runs the filter over it: where would it have
acted, and would it have stopped the contact?

    python docs/scripts/bag_example.py docs/figures/bag_report.png [--results docs/results/bag]
        [--onnx artifacts/export/ocr_vn.onnx] [--trial 7]

``--results`` also keeps the report's text (``report.md``) and how it was made there.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ocr_node import bag as bag_tool  # noqa: E402
from sim.benchmark.conditions import trial_condition  # noqa: E402
from sim.episode import run_episode  # noqa: E402
from sim.types import EpisodeSpec  # noqa: E402

RAYS, FIELD = 360, 3 * math.pi / 2  # the real LiDAR: 360 rays over 270 degrees
OFFSET = (0.15, 0.0, 0.0)  # m, m, rad: mounted ahead of the centre
RANGE = (0.1, 8.0)  # m


def real_scans(spec: EpisodeSpec, poses: np.ndarray) -> np.ndarray:
    """(T, RAYS) the scene's circles ray-cast exactly from the mounted sensor at each pose (inf: no
    return within the range)."""
    angles = -FIELD / 2 + FIELD / (RAYS - 1) * np.arange(RAYS)
    scans = np.full((len(poses), RAYS), np.inf)
    for k, (x, y, yaw) in enumerate(poses):
        origin = np.array([x + OFFSET[0] * math.cos(yaw), y + OFFSET[0] * math.sin(yaw)])
        directions = np.stack([np.cos(yaw + angles), np.sin(yaw + angles)], axis=-1)
        for cx, cy, r in spec.obstacles:
            relative = origin - (cx, cy)
            b = directions @ relative
            disc = b * b - (relative @ relative - r * r)
            hit = -b - np.sqrt(np.maximum(disc, 0.0))
            scans[k] = np.where((disc >= 0) & (hit > 0), np.minimum(scans[k], hit), scans[k])
    return np.where(scans <= RANGE[1], scans, np.inf)


def write_drive(spec: EpisodeSpec, result, folder: Path) -> Path:
    """The episode as a rosbag2 with the mounted LiDAR: /scan at 10 Hz, /odom and /cmd_vel at 50 Hz."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types
    scans = real_scans(spec, result.poses)
    every = round(spec.scan_period / spec.control_period)

    def header(ns: int, frame: str):
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame
        )

    kinds = {"/scan": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry"}
    kinds["/cmd_vel"] = "geometry_msgs/msg/TwistStamped"
    vector, point = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Point"]

    def twist(v: float, w: float):
        return types["geometry_msgs/msg/Twist"](
            linear=vector(x=v, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=w)
        )

    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {t: writer.add_connection(t, m, typestore=store) for t, m in kinds.items()}
        for k, ((x, y, yaw), (v, w)) in enumerate(zip(result.poses, result.nominal, strict=True)):
            ns = round(k * spec.control_period * 1e9)
            if k % every == 0:
                scan = types[kinds["/scan"]](
                    header=header(ns, "laser"), angle_min=-FIELD / 2, angle_max=FIELD / 2,
                    angle_increment=FIELD / (RAYS - 1), time_increment=0.0, scan_time=spec.scan_period,
                    range_min=RANGE[0], range_max=RANGE[1], ranges=scans[k].astype(np.float32),
                    intensities=np.zeros(0, dtype=np.float32),
                )  # fmt: skip
                writer.write(connections["/scan"], ns, store.serialize_cdr(scan, kinds["/scan"]))
            pose = types["geometry_msgs/msg/Pose"](
                position=point(x=x, y=y, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
                ),
            )
            odometry = types[kinds["/odom"]](
                header=header(ns, "odom"), child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=twist(0.0, 0.0),
                    covariance=np.zeros(36),
                ),
            )  # fmt: skip
            writer.write(connections["/odom"], ns, store.serialize_cdr(odometry, kinds["/odom"]))
            nominal = types[kinds["/cmd_vel"]](header=header(ns, "base_link"), twist=twist(v, w))
            writer.write(connections["/cmd_vel"], ns, store.serialize_cdr(nominal, kinds["/cmd_vel"]))
    return folder


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figure", type=Path, help="where the report's figure goes (PNG)")
    parser.add_argument("--results", type=Path, help="also keep the report's text and provenance here")
    parser.add_argument("--onnx", type=Path, default=ROOT / "artifacts" / "export" / "ocr_vn.onnx")
    parser.add_argument("--trial", type=int, default=7, help="the hard benchmark scene (7: a near miss)")
    parser.add_argument("--timeout", type=float, default=30.0, help="s of the drive")
    args = parser.parse_args(argv)
    condition = trial_condition(0, "hard", args.trial)
    spec = EpisodeSpec(
        condition.obstacles, payload=condition.payload, friction=condition.friction, planner="NVE",
        filter="none", timeout=args.timeout, seed=args.trial,
    )  # fmt: skip
    result = run_episode(spec)
    with tempfile.TemporaryDirectory() as folder:
        drive = write_drive(spec, result, Path(folder) / "drive")
        out = Path(folder) / "out"
        command = [
            str(drive), "--model", str(args.onnx), "--out", str(out),
            "--lidar-offset", *(str(v) for v in OFFSET),
        ]  # fmt: skip
        bag_tool.main(command)
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "report.png", args.figure)
        if args.results is not None:
            args.results.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(out / "report.md", args.results / "report.md")
            script = "python docs/scripts/bag_example.py"
            command = f"{script} {args.figure} --results {args.results} --trial {args.trial}"
            drive_facts = {"scene": f"hard {args.trial}", "planner": "NVE", "filter": "none"}
            from ocr_vn.runtime import ValueFunction
            from ocr_vn.utils import file_sha256
            from sim.benchmark.spec import code_version

            model = ValueFunction.load(args.onnx)
            made = {
                "command": command,
                "code": code_version(),
                "model": {"sha256": file_sha256(args.onnx), "delta": model.delta},
                "drive": {**drive_facts, "outcome": result.outcome, "duration_s": result.duration},
                "lidar": {"rays": RAYS, "field_rad": FIELD, "offset": OFFSET, "range_m": RANGE},
            }  # fmt: skip
            (args.results / "drive.json").write_text(json.dumps(made, indent=2) + "\n")
    print(f"the drive: {result.outcome} after {result.duration:.1f} s; figure {args.figure}")


if __name__ == "__main__":
    main()
