"""An episode as a ROS 2 bag: the simulated robot in standard message types, for ``ros2 bag play``.

``write_bag(spec, result, path)`` writes one rosbag2 folder (``path/metadata.yaml`` and
``path/<name>.mcap``, MCAP storage, CDR-serialized messages, bag format version 9) with the
common ``sensor_msgs``, ``nav_msgs``, ``geometry_msgs``, ``std_msgs`` and ``tf2_msgs`` types, so a
ROS 2 stack can replay the episode against its own nodes (``ros2 bag play path``), and Foxglove
can open the ``.mcap`` directly (its 3D panel draws ``/scan`` in ``base_link``, placed by
``/tf``). Read it in Python with ``rosbags.highlevel.AnyReader``. ``sim.viz.log`` is the richer,
Foxglove-only log (the scene, the Go1's body, every filter field as a plottable number); this is
the interchange format.

The bag needs the ``bag`` extra (``pip install -e '.[bag]'``: the pure-Python ``rosbags``
package); nothing here runs unless ``write_bag`` is called.

Time: step k's bag timestamp and ``header.stamp`` are both its sim time ``k * control_period``
from 0 (nanoseconds, rounded), so the stamps lie in 1970: replay with ``ros2 bag play --clock``
and run the receiving nodes with ``use_sim_time:=true``, or tf will drop the transforms as stale.
Frames follow REP 105: ``odom`` is the arena's (x, y in the floor, z up), ``base_link`` the
robot's disc centre at height 0 (x forward, y left).

Topics (one message per control step k = 0 .. T-1 unless said otherwise):

- ``/scan`` (``sensor_msgs/msg/LaserScan``, one per scan: the steps k with ``k % interval == 0``
  of ``sim.episode.scan_steps``, stamped at the step it was taken): frame ``base_link`` (``laser``
  when the LiDAR has a ``mounting_offset``, placed by ``/tf``); ``angle_min`` = the first bearing
  (-pi rad), ``angle_max`` = the last (pi - angle_increment), ``angle_increment`` = 2 pi /
  num_rays (rad, counter-clockwise from x); ``time_increment`` 0 (the simulated rays are
  simultaneous); ``scan_time`` = ``scan_period`` (s); ``range_min``, ``range_max`` = the LiDAR's
  (m); ``ranges`` float32 m, the scan (a ray that hit nothing reads ``range_max``, which ROS
  treats as no return); no ``intensities``.
- ``/odom`` (``nav_msgs/msg/Odometry``): ``odom`` -> child ``base_link``; the pose at the start of
  step k (x, y m at z 0; yaw as a quaternion about z), the simulator's true pose, which is what the
  filter read for the disc (it has no state estimator; plus ``pose_noise`` when the spec sets
  it) but not the Go1's own estimate, which the filter read for the Go1 and the result does not
  keep; its twist, in ``base_link``, the twist applied over the previous step (``linear.x`` = v
  m/s, ``angular.z`` = w rad/s; zero at k = 0), the command and not a measured velocity. The
  covariances are zero (the pose is exact).
- ``/cmd_vel`` (``geometry_msgs/msg/TwistStamped``, frame ``base_link``): the planner's nominal
  twist of step k (``linear.x`` = v m/s, ``angular.z`` = w rad/s).
- ``/cmd_vel_safe`` (``geometry_msgs/msg/TwistStamped``, frame ``base_link``): the twist the filter
  applied at step k (its output, which the low-level controller followed), in the same units.
- ``/ocr/status`` (``std_msgs/msg/String``): a JSON object, ``step``, ``t`` (s) and ``active``
  (bool, the filter replaced the nominal twist); for the filters that keep records (the OCR
  modes, the oracles) also ``value`` (m, V_psi at x_r or the exact V), ``delta`` (m),
  ``bound`` [xy m/s, theta rad/s], ``slack``, ``faulty_rays`` (count), ``bound_clipped`` (bool),
  ``turn`` (+1 left, -1 right, 0), ``blocked`` (bool) and ``gradient`` [3] (dV/dx_r in 1, 1,
  m/rad).
- ``/tf`` (``tf2_msgs/msg/TFMessage``): ``odom`` -> ``base_link``, the same true pose as
  ``/odom``; with a LiDAR ``mounting_offset``, also ``base_link`` -> ``laser`` (x, y m).

The bag's ``custom_data`` (in ``metadata.yaml`` and the MCAP's ``rosbag2`` metadata record)
holds the spec and the outcome as strings, the keys of ``sim.viz.log``'s ``episode`` record
(JSON for arrays): planner, policy, filter, obstacles, walls, start, goal, goal_radius,
control_period, scan_period, seed, outcome, duration, delta, obstacle_height, lidar_height.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ocr_vn.spec import LidarSpec
from sim.episode import scan_steps
from sim.robots import policy_kind
from sim.types import EpisodeResult, EpisodeSpec
from sim.viz.log import _check_lengths, _metadata

INSTALL_HINT = "pip install -e '.[bag]' (or: pip install rosbags)"
TOPICS: dict[str, str] = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/cmd_vel_safe": "geometry_msgs/msg/TwistStamped",
    "/ocr/status": "std_msgs/msg/String",
    "/tf": "tf2_msgs/msg/TFMessage",
}


def stamp_ns(spec: EpisodeSpec, k: int) -> int:
    """Step ``k``'s bag timestamp and ``header.stamp``: ``k * control_period`` s in ns (rounded,
    as ``sim.viz.log``'s log time)."""
    return round(k * spec.control_period * 1e9)


def status(result: EpisodeResult, k: int, t: float) -> dict[str, Any]:
    """Step ``k``'s ``/ocr/status`` object (see the module docstring) at sim time ``t`` s."""
    if not result.records:
        return {"step": k, "t": t, "active": bool(result.active[k])}
    record = result.records[k]
    return {
        "step": k,
        "t": t,
        "active": bool(record.active),
        "value": float(record.value),
        "delta": float(record.delta),
        "bound": [float(record.bound[0]), float(record.bound[1])],
        "slack": float(record.slack),
        "faulty_rays": int(record.faulty_rays),
        "bound_clipped": bool(record.bound_clipped),
        "turn": int(record.turn),
        "blocked": bool(record.blocked),
        "gradient": [float(g) for g in np.asarray(record.grad).reshape(3)],
    }


class _Messages:
    """The ROS 2 messages of an episode, built from a typestore's classes."""

    def __init__(self, types: dict[str, type], lidar: LidarSpec, scan_period: float):
        self.types, self.lidar, self.scan_period = types, lidar, float(scan_period)
        self.scan_frame = "base_link" if lidar.mounting_offset == (0.0, 0.0) else "laser"
        self.bearings = np.asarray(lidar.bearings(), dtype=float)
        self.zero_covariance = np.zeros(36)

    def _new(self, msgtype: str, **fields: Any) -> Any:
        return self.types[msgtype](**fields)

    def header(self, ns: int, frame_id: str) -> Any:
        stamp = self._new("builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return self._new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)

    def vector(self, x: float, y: float, z: float) -> Any:
        return self._new("geometry_msgs/msg/Vector3", x=x, y=y, z=z)

    def yaw(self, yaw: float) -> Any:
        """The quaternion of a rotation by ``yaw`` rad about z."""
        return self._new(
            "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )

    def twist(self, twist: np.ndarray) -> Any:
        v, w = (float(u) for u in twist)
        return self._new(
            "geometry_msgs/msg/Twist", linear=self.vector(v, 0.0, 0.0), angular=self.vector(0.0, 0.0, w)
        )

    def twist_stamped(self, ns: int, twist: np.ndarray) -> Any:
        return self._new(
            "geometry_msgs/msg/TwistStamped", header=self.header(ns, "base_link"), twist=self.twist(twist)
        )

    def scan(self, ns: int, ranges: np.ndarray) -> Any:
        return self._new(
            "sensor_msgs/msg/LaserScan",
            header=self.header(ns, self.scan_frame),
            angle_min=float(self.bearings[0]),
            angle_max=float(self.bearings[-1]),
            angle_increment=2 * math.pi / self.lidar.num_rays,
            time_increment=0.0,
            scan_time=self.scan_period,
            range_min=self.lidar.min_range,
            range_max=self.lidar.max_range,
            ranges=np.asarray(ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def odometry(self, ns: int, pose: np.ndarray, twist: np.ndarray) -> Any:
        x, y, yaw = (float(p) for p in pose)
        position = self._new("geometry_msgs/msg/Point", x=x, y=y, z=0.0)
        return self._new(
            "nav_msgs/msg/Odometry",
            header=self.header(ns, "odom"),
            child_frame_id="base_link",
            pose=self._new(
                "geometry_msgs/msg/PoseWithCovariance",
                pose=self._new("geometry_msgs/msg/Pose", position=position, orientation=self.yaw(yaw)),
                covariance=self.zero_covariance,
            ),
            twist=self._new(
                "geometry_msgs/msg/TwistWithCovariance",
                twist=self.twist(twist),
                covariance=self.zero_covariance,
            ),
        )

    def transforms(self, ns: int, pose: np.ndarray) -> Any:
        x, y, yaw = (float(p) for p in pose)
        pairs = [("odom", "base_link", self.vector(x, y, 0.0), self.yaw(yaw))]
        if self.scan_frame != "base_link":
            pairs.append(
                ("base_link", self.scan_frame, self.vector(*self.lidar.mounting_offset, 0.0), self.yaw(0.0))
            )
        return self._new(
            "tf2_msgs/msg/TFMessage",
            transforms=[
                self._new(
                    "geometry_msgs/msg/TransformStamped",
                    header=self.header(ns, parent),
                    child_frame_id=child,
                    transform=self._new("geometry_msgs/msg/Transform", translation=offset, rotation=rotation),
                )
                for parent, child, offset, rotation in pairs
            ],
        )

    def string(self, data: str) -> Any:
        return self._new("std_msgs/msg/String", data=data)


def write_bag(
    spec: EpisodeSpec,
    result: EpisodeResult,
    path: Path | str,
    lidar: LidarSpec | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Writes the episode as a rosbag2 folder (MCAP storage; the topics of the module docstring), atomically.

    Args:
        spec: the episode (its periods give the stamps; its robot's arena, the metadata's heights).
        result: its ``EpisodeResult`` (T steps; ``records`` empty or of length T).
        path: the bag's folder, created whole by one rename of a hidden temporary sibling (the
            parent folders are created).
        lidar: the sensor the scans came from (the model's ``ValueFunction.spec.lidar``); None:
            the contract's default ``LidarSpec()``.
        overwrite: replace an existing ``path`` (file or folder); False refuses it.

    Returns:
        ``path``.

    Raises:
        ImportError: without the ``rosbags`` package, naming the pip command.
        FileExistsError: when ``path`` exists and ``overwrite`` is False.
        ValueError: when the result's arrays disagree in length or with the LiDAR.
    """
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError as err:
        raise ImportError(f"write_bag needs the rosbags package: {INSTALL_HINT}") from err
    lidar = LidarSpec() if lidar is None else lidar
    path = Path(path)
    _check_lengths(result)
    steps = len(result.poses)
    if np.shape(result.scans)[1:] != (lidar.num_rays,):
        raise ValueError(
            f"result.scans must be (T, {lidar.num_rays}) for the LiDAR's {lidar.num_rays} rays, "
            f"got {np.shape(result.scans)}"
        )
    _refuse_existing(path, overwrite)
    custom_data = _metadata(spec, result, policy_kind(spec.policy).arena(spec))
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    messages = _Messages(typestore.types, lidar, spec.scan_period)
    captured = scan_steps(spec, steps)

    def write(bag: Path) -> None:
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            for key, value in custom_data.items():
                writer.set_custom_data(key, value)
            connections = {
                topic: writer.add_connection(topic, msgtype, typestore=typestore)
                for topic, msgtype in TOPICS.items()
            }

            def add(topic: str, ns: int, message: Any) -> None:
                writer.write(connections[topic], ns, typestore.serialize_cdr(message, TOPICS[topic]))

            zero = np.zeros(2)
            for k in range(steps):
                ns = stamp_ns(spec, k)
                if captured[k] == k:
                    add("/scan", ns, messages.scan(ns, result.scans[k]))
                previous = result.applied[k - 1] if k else zero
                add("/odom", ns, messages.odometry(ns, result.poses[k], previous))
                add("/cmd_vel", ns, messages.twist_stamped(ns, result.nominal[k]))
                add("/cmd_vel_safe", ns, messages.twist_stamped(ns, result.applied[k]))
                add(
                    "/ocr/status", ns, messages.string(json.dumps(status(result, k, k * spec.control_period)))
                )
                add("/tf", ns, messages.transforms(ns, result.poses[k]))

    return _atomic_folder(path, write, overwrite)


def _refuse_existing(path: Path, overwrite: bool) -> None:
    if not overwrite and (path.exists() or path.is_symlink()):
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")


def _atomic_folder(path: Path, write: Callable[[Path], None], overwrite: bool) -> Path:
    """Writes a folder whole or not at all: ``write(folder)`` creates it under ``path``'s own name
    inside a hidden temporary sibling (``.<name>.*.tmp``; rosbag2 names its storage file after the
    folder), its files are fsynced, then one rename puts it at ``path``. A crash or an error leaves
    at most that hidden sibling, never a bag at ``path`` that looks whole."""
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        folder = staging / path.name
        write(folder)
        for file in folder.iterdir():
            with open(file, "rb+") as stream:
                os.fsync(stream.fileno())
        _refuse_existing(path, overwrite)  # again: another writer may have finished meanwhile
        replaced = staging / "replaced"
        if path.exists() or path.is_symlink():
            os.rename(path, replaced)  # a folder cannot be renamed over a full one: move it aside
        try:
            os.rename(folder, path)
        except BaseException:
            if replaced.exists() or replaced.is_symlink():
                os.rename(replaced, path)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return path
