"""An episode's log as an MCAP file for Foxglove: every control step, scrubbable.

``write_log(spec, result, path)`` writes one MCAP file (zstd-compressed chunks) of JSON messages
with JSON Schemas; open it with Foxglove (app.foxglove.dev or the desktop app: "Open local
file"), read it in Python with ``mcap.reader.make_reader``, or inspect it with the ``mcap`` CLI.
Foxglove's 3D panel draws the ``foxglove.*`` schemas; its Plot panel plots any numeric field of
the others by path (``/control.applied.v``, ``/filter.value``).

The log needs the ``log`` extra (``pip install -e '.[log]'``: the pure-Python ``mcap`` package,
about 20 kB); nothing here runs unless ``write_log`` is called.

Time: each message's log and publish time, and its ``timestamp``, is the step's sim time
``k * control_period`` from 0 (Foxglove shows it as seconds after 1970-01-01). Frame ``world``
is the arena's (x, y in the floor, z up); ``base_link`` is the robot's disc centre at height 0.

Topics (one message per control step k = 0 .. T-1 unless said otherwise):

- ``/scene`` (``foxglove.SceneUpdate``, once at t = 0): the obstacles as grey cylinders
  (diameter 2r, the arena's ``obstacle_height``: 0.3 m for the disc, 1 m for the Go1), the walls
  as cubes, the goal as a translucent gold disc of ``goal_radius``; all in ``world``, m.
- ``/tf`` (``foxglove.FrameTransform``): ``world`` -> ``base_link``, the true pose (m, yaw as a
  quaternion about z).
- ``/robot/pose`` (``foxglove.PoseInFrame``, frame ``world``): the same true pose; Foxglove can
  draw its history as the path.
- ``/lidar/points`` (``foxglove.PointCloud``, frame ``world``): the latest scan at step k, one point
  per ray at the sensor's position (the scan's pose estimate with the LiDAR's mounting offset) plus
  the reading along the ray's bearing; packed little-endian float32 fields ``x``, ``y``, ``z`` (m; z
  is the height the scan was taken from, ``sim.viz.body.scan_heights``: the disc's mid-height, the
  Go1's trunk-mounted sensor bobbing with the gait), ``range`` (m) and ``hit`` (1 where the ray hit
  an obstacle, 0 where it read ``max_range``); 20 bytes per point.
- ``/control`` (``ocr.Control``): ``step``; ``t`` (s); ``pose`` {x m, y m, yaw rad} (true);
  ``scan_pose`` {x m, y m, yaw rad} (the estimate the latest scan was taken at);
  ``nominal`` and ``applied`` {v m/s, w rad/s}; ``active`` (bool, the filter replaced the
  nominal twist); ``clearance`` (m, the disc's distance to the nearest obstacle after the step);
  ``speed`` (m/s, planar speed after the step).
- ``/filter`` (``ocr.FilterRecord``, only for filters that keep records: the OCR modes and the
  oracles): ``step``; ``t`` (s); ``value`` (m, V_psi at x_r, or the exact V for an oracle);
  ``delta`` (m, the level it is compared with); ``bound`` {xy m/s, theta rad/s} (the disturbance
  bound fed to the network and the QP); ``active`` (bool); ``slack`` (the QP's slack, 0 when
  inactive); ``bound_clipped`` (bool); ``faulty_rays`` (count); ``turn`` (+1 left, -1 right, 0);
  ``blocked`` (bool); and ``gradient`` [3] (dV/dx_r in 1, 1, m/rad).

A scene with movers (``sim.movers``) adds ``/movers`` (``foxglove.SceneUpdate``, in ``world``): each
shown mover at step k, a person as an orange cylinder, the box as an orange cube turned to its yaw,
and a deletion of every entity before it, so that a hidden box is not drawn.

An articulated robot (``sim.robots.PolicyKind.articulated``: the Go1) adds its body, replayed from
the recorded joint trajectory ``EpisodeResult.qpos`` (Foxglove draws it walking):

- ``/robot/model`` (``foxglove.SceneUpdate``, once at t = 0): one entity per link, in that link's
  frame (``frame_id`` the MuJoCo body's name, ``frame_locked``, so it moves with the frame), its
  collision geoms as primitives in the model's colours: spheres, cylinders, and each capsule as a
  cylinder between two spheres (m).
- ``/robot/tf`` (``foxglove.FrameTransforms``): every link's frame from its parent's: ``world`` ->
  ``trunk`` (the trunk's position and attitude), ``trunk`` -> ``FR_hip`` -> ``FR_thigh`` ->
  ``FR_calf``, ... (m, unit quaternions).
- ``/robot/joints`` (``ocr.JointState``): ``step``; ``t`` (s); ``position`` {joint name: rad} (the
  12 hinges: ``FR_hip_joint`` (abduction), ``FR_thigh_joint``, ``FR_calf_joint``, ...);
  ``trunk_height`` (m, the trunk frame's height above the floor).

The file's metadata record ``episode`` holds the spec and the outcome as strings (JSON for
arrays): planner, policy, filter, obstacles, start, goal, goal_radius, control_period,
scan_period, seed, outcome, duration, delta, obstacle_height, lidar_height.
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ocr_vn.spec import LidarSpec
from ocr_vn.utils import atomic_write
from sim.arena import SceneSpec
from sim.lidar import scan_points
from sim.robots import policy_kind
from sim.types import EpisodeResult, EpisodeSpec, Scene
from sim.viz.body import check_replayable, place, replay_scene, scan_heights

INSTALL_HINT = "pip install -e '.[log]' (or: pip install 'mcap>=1.2')"
_FLOAT32 = 7  # foxglove.NumericType
_POINT_FIELDS = ("x", "y", "z", "range", "hit")


def _time(nanoseconds: int) -> dict[str, int]:
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def _object(title: str, **properties: Any) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": properties}


_NUMBER, _INTEGER, _BOOLEAN, _STRING = ({"type": t} for t in ("number", "integer", "boolean", "string"))
_TIME = _object("time", sec=_INTEGER, nsec=_INTEGER)
_VECTOR3 = _object("foxglove.Vector3", x=_NUMBER, y=_NUMBER, z=_NUMBER)
_QUATERNION = _object("foxglove.Quaternion", x=_NUMBER, y=_NUMBER, z=_NUMBER, w=_NUMBER)
_POSE = _object("foxglove.Pose", position=_VECTOR3, orientation=_QUATERNION)
_COLOR = _object("foxglove.Color", r=_NUMBER, g=_NUMBER, b=_NUMBER, a=_NUMBER)
_PLANAR = _object("ocr.PlanarPose", x=_NUMBER, y=_NUMBER, yaw=_NUMBER)
_TWIST = _object("ocr.Twist", v=_NUMBER, w=_NUMBER)
_FRAME_TRANSFORM = _object(
    "foxglove.FrameTransform",
    timestamp=_TIME,
    parent_frame_id=_STRING,
    child_frame_id=_STRING,
    translation=_VECTOR3,
    rotation=_QUATERNION,
)
_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.SceneUpdate": _object(
        "foxglove.SceneUpdate",
        deletions={
            "type": "array",
            "items": _object("foxglove.SceneEntityDeletion", timestamp=_TIME, type=_INTEGER, id=_STRING),
        },
        entities={
            "type": "array",
            "items": _object(
                "foxglove.SceneEntity",
                timestamp=_TIME,
                frame_id=_STRING,
                id=_STRING,
                frame_locked=_BOOLEAN,
                cubes={
                    "type": "array",
                    "items": _object("foxglove.CubePrimitive", pose=_POSE, size=_VECTOR3, color=_COLOR),
                },
                cylinders={
                    "type": "array",
                    "items": _object(
                        "foxglove.CylinderPrimitive",
                        pose=_POSE,
                        size=_VECTOR3,
                        bottom_scale=_NUMBER,
                        top_scale=_NUMBER,
                        color=_COLOR,
                    ),
                },
                spheres={
                    "type": "array",
                    "items": _object("foxglove.SpherePrimitive", pose=_POSE, size=_VECTOR3, color=_COLOR),
                },
            ),
        },
    ),
    "foxglove.FrameTransform": _FRAME_TRANSFORM,
    "foxglove.FrameTransforms": _object(
        "foxglove.FrameTransforms",
        transforms={"type": "array", "items": _FRAME_TRANSFORM},
    ),
    "ocr.JointState": _object(
        "ocr.JointState",
        step=_INTEGER,
        t=_NUMBER,
        position={"type": "object", "additionalProperties": _NUMBER},
        trunk_height=_NUMBER,
    ),
    "foxglove.PoseInFrame": _object("foxglove.PoseInFrame", timestamp=_TIME, frame_id=_STRING, pose=_POSE),
    "foxglove.PointCloud": _object(
        "foxglove.PointCloud",
        timestamp=_TIME,
        frame_id=_STRING,
        pose=_POSE,
        point_stride=_INTEGER,
        fields={
            "type": "array",
            "items": _object("foxglove.PackedElementField", name=_STRING, offset=_INTEGER, type=_INTEGER),
        },
        data={"type": "string", "contentEncoding": "base64"},
    ),
    "ocr.Control": _object(
        "ocr.Control",
        step=_INTEGER,
        t=_NUMBER,
        pose=_PLANAR,
        scan_pose=_PLANAR,
        nominal=_TWIST,
        applied=_TWIST,
        active=_BOOLEAN,
        clearance=_NUMBER,
        speed=_NUMBER,
    ),
    "ocr.FilterRecord": _object(
        "ocr.FilterRecord",
        step=_INTEGER,
        t=_NUMBER,
        value=_NUMBER,
        delta=_NUMBER,
        bound=_object("ocr.Bound", xy=_NUMBER, theta=_NUMBER),
        active=_BOOLEAN,
        slack=_NUMBER,
        bound_clipped=_BOOLEAN,
        faulty_rays=_INTEGER,
        turn=_INTEGER,
        blocked=_BOOLEAN,
        gradient={"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3},
    ),
}
TOPICS: dict[str, str] = {
    "/scene": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransform",
    "/robot/pose": "foxglove.PoseInFrame",
    "/lidar/points": "foxglove.PointCloud",
    "/control": "ocr.Control",
    "/filter": "ocr.FilterRecord",
    "/robot/model": "foxglove.SceneUpdate",
    "/robot/tf": "foxglove.FrameTransforms",
    "/robot/joints": "ocr.JointState",
    "/movers": "foxglove.SceneUpdate",
}
ROBOT_TOPICS = ("/robot/model", "/robot/tf", "/robot/joints")  # an articulated robot's only


def _yaw_pose(x: float, y: float, z: float, yaw: float) -> dict[str, dict[str, float]]:
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
    }


def _scene_update(spec: EpisodeSpec, arena: SceneSpec) -> dict[str, Any]:
    """The static scene: obstacles and walls at the arena's height, and the goal (all in ``world``, m)."""
    grey, gold = {"r": 0.55, "g": 0.55, "b": 0.6, "a": 1.0}, {"r": 1.0, "g": 0.75, "b": 0.0, "a": 0.5}
    height = float(arena.obstacle_height)

    def cylinder(x: float, y: float, z: float, diameter: float, tall: float, color: dict) -> dict[str, Any]:
        return {
            "pose": _yaw_pose(x, y, z, 0.0),
            "size": {"x": diameter, "y": diameter, "z": tall},
            "bottom_scale": 1.0,
            "top_scale": 1.0,
            "color": color,
        }

    cylinders = [cylinder(cx, cy, height / 2, 2 * r, height, grey) for cx, cy, r in arena.circles]
    goal_diameter = 2 * float(spec.goal_radius)
    cylinders.append(cylinder(float(spec.goal[0]), float(spec.goal[1]), 0.005, goal_diameter, 0.01, gold))
    cubes = [
        {
            "pose": _yaw_pose(px, py, height / 2, 0.0),
            "size": {"x": 2 * sx, "y": 2 * sy, "z": height},
            "color": {"r": 0.6, "g": 0.5, "b": 0.4, "a": 1.0},
        }
        for px, py, sx, sy in arena.wall_boxes()
    ]
    entity = {"timestamp": _time(0), "frame_id": "world", "id": "arena", "frame_locked": False}
    return {"entities": [{**entity, "cylinders": cylinders, "cubes": cubes}]}


def _movers_update(arena: SceneSpec, states: np.ndarray, stamp: dict[str, int]) -> dict[str, Any]:
    """The movers shown at one step (``states`` (m, 3): x, y, yaw; NaN hidden), all in ``world``, m."""
    orange, height = {"r": 0.85, "g": 0.45, "b": 0.2, "a": 1.0}, float(arena.obstacle_height)
    entities = []
    for j, (mover, (x, y, yaw)) in enumerate(zip(arena.movers, states.tolist(), strict=True)):
        if not math.isfinite(x):
            continue
        side = 2 * float(mover.size)
        shape = {
            "pose": _yaw_pose(x, y, height / 2, yaw),
            "size": {"x": side, "y": side, "z": height},
            "color": orange,
        }
        kind = (
            {"cylinders": [{**shape, "bottom_scale": 1.0, "top_scale": 1.0}]}
            if mover.kind == "person"
            else {"cubes": [shape]}
        )
        entities.append(
            {"timestamp": stamp, "frame_id": "world", "id": f"mover{j}", "frame_locked": False, **kind}
        )
    return {"deletions": [{"timestamp": stamp, "type": 1}], "entities": entities}


def _record_message(record: Any, step: int, t: float) -> dict[str, Any]:
    message = {
        "step": step,
        "t": t,
        "value": float(record.value),
        "delta": float(record.delta),
        "bound": {"xy": float(record.bound[0]), "theta": float(record.bound[1])},
        "active": bool(record.active),
        "slack": float(record.slack),
        "bound_clipped": bool(record.bound_clipped),
        "faulty_rays": int(record.faulty_rays),
        "turn": int(record.turn),
        "blocked": bool(record.blocked),
    }
    message["gradient"] = [float(g) for g in np.asarray(record.grad).reshape(3)]
    return message


def _planar(pose: np.ndarray) -> dict[str, float]:
    return {"x": float(pose[0]), "y": float(pose[1]), "yaw": float(pose[2])}


def _check_lengths(result: EpisodeResult) -> None:
    """A ValueError unless every per-step field has the steps of ``result.poses``."""
    steps = len(result.poses)
    lengths = {
        name: len(getattr(result, name))
        for name in ("nominal", "applied", "active", "clearance", "speed", "scans", "scan_poses")
    }
    if any(n != steps for n in lengths.values()) or len(result.records) not in (0, steps):
        raise ValueError(
            f"every per-step field must have the {steps} steps of result.poses (records: 0 or {steps}), "
            f"got {lengths} and {len(result.records)} records"
        )


def _point_clouds(result: EpisodeResult, lidar: LidarSpec, heights: np.ndarray) -> list[dict[str, Any]]:
    """One ``foxglove.PointCloud`` body per step (without its timestamp): the latest scan in ``world``,
    at the heights (T,) m it was taken from."""
    points, hits = scan_points(result.scans, result.scan_poses, lidar)
    clouds = np.empty((len(result.poses), lidar.num_rays, len(_POINT_FIELDS)), dtype="<f4")
    clouds[..., :2], clouds[..., 3], clouds[..., 4] = points, result.scans, hits
    clouds[..., 2] = np.asarray(heights)[:, None]
    point_fields = [{"name": n, "offset": 4 * i, "type": _FLOAT32} for i, n in enumerate(_POINT_FIELDS)]
    return [
        {
            "frame_id": "world",
            "pose": _yaw_pose(0.0, 0.0, 0.0, 0.0),
            "point_stride": 4 * len(_POINT_FIELDS),
            "fields": point_fields,
            "data": base64.b64encode(cloud.tobytes()).decode(),
        }
        for cloud in clouds
    ]


def _pose(position: np.ndarray, quaternion: np.ndarray) -> dict[str, dict[str, float]]:
    """A ``foxglove.Pose`` from a position (3,) m and a MuJoCo quaternion (4,) (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quaternion)
    return {
        "position": dict(zip("xyz", (float(v) for v in position), strict=True)),
        "orientation": {"x": x, "y": y, "z": z, "w": w},
    }


def _robot_bodies(model: mujoco.MjModel) -> list[int]:
    """The robot's bodies: every body but the world and the movers' mocap bodies (``/movers``)."""
    return [b for b in range(1, model.nbody) if model.body_mocapid[b] < 0]


def _robot_model(scene: Scene) -> dict[str, Any]:
    """The robot's links as ``foxglove.SceneUpdate`` entities, each in its own body's frame."""
    model, entities = scene.model, []
    for body in _robot_bodies(model):
        cubes, spheres, cylinders = [], [], []
        for g in np.flatnonzero(model.geom_bodyid == body).tolist():
            kind, size = int(model.geom_type[g]), model.geom_size[g]
            position, quaternion = model.geom_pos[g], model.geom_quat[g]
            r = float(size[0])
            color = dict(zip("rgba", (float(v) for v in model.geom_rgba[g]), strict=True))
            ball = {"x": 2 * r, "y": 2 * r, "z": 2 * r}
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                box = dict(zip("xyz", (2 * float(v) for v in size), strict=True))
                cubes.append({"pose": _pose(position, quaternion), "size": box, "color": color})
            elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                spheres.append({"pose": _pose(position, quaternion), "size": ball, "color": color})
            elif kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
                half = float(size[1])
                cylinders.append({
                    "pose": _pose(position, quaternion), "size": {"x": 2 * r, "y": 2 * r, "z": 2 * half},
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": color,
                })  # fmt: skip
                if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # the caps: spheres at the axis's ends
                    axis = np.zeros(3)
                    mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, half]), quaternion)
                    for end in (position + axis, position - axis):
                        spheres.append({"pose": _pose(end, quaternion), "size": ball, "color": color})
            else:
                raise ValueError(
                    f"geom {g} of type {kind} has no Foxglove primitive here (box, sphere, cylinder, capsule)"
                )
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
        entities.append({
            "timestamp": _time(0), "frame_id": name, "id": f"robot/{name}", "frame_locked": True,
            "cubes": cubes, "cylinders": cylinders, "spheres": spheres,
        })  # fmt: skip
    return {"entities": entities}


def _link_transforms(scene: Scene, stamp: dict[str, int]) -> dict[str, Any]:
    """A ``foxglove.FrameTransforms`` of every link of the placed ``scene`` from its parent's frame."""
    model, data, transforms = scene.model, scene.data, []
    inverse, relative, offset = np.zeros(4), np.zeros(4), np.zeros(3)
    for body in _robot_bodies(model):
        parent = int(model.body_parentid[body])
        mujoco.mju_negQuat(inverse, data.xquat[parent])  # world: the identity
        mujoco.mju_mulQuat(relative, inverse, data.xquat[body])
        mujoco.mju_rotVecQuat(offset, data.xpos[body] - data.xpos[parent], inverse)
        pose = _pose(offset, relative)
        transforms.append({
            "timestamp": stamp,
            "parent_frame_id": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, parent),
            "child_frame_id": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body),
            "translation": pose["position"], "rotation": pose["orientation"],
        })  # fmt: skip
    return {"transforms": transforms}


def _joints(scene: Scene) -> list[tuple[str, int]]:
    """(name, qpos address) of the robot's hinge joints."""
    model = scene.model
    return [
        (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j), int(model.jnt_qposadr[j]))
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]


def _step_messages(result: EpisodeResult, k: int, t: float, stamp: dict[str, int]) -> dict[str, dict]:
    """The messages of step ``k`` on ``/tf``, ``/robot/pose``, ``/control`` and (with records) ``/filter``."""
    x, y, yaw = (float(v) for v in result.poses[k])
    pose = _yaw_pose(x, y, 0.0, yaw)
    nominal, applied = result.nominal[k], result.applied[k]
    messages = {
        "/tf": {
            "timestamp": stamp,
            "parent_frame_id": "world",
            "child_frame_id": "base_link",
            "translation": pose["position"],
            "rotation": pose["orientation"],
        },
        "/robot/pose": {"timestamp": stamp, "frame_id": "world", "pose": pose},
        "/control": {
            "step": k,
            "t": t,
            "pose": _planar(result.poses[k]),
            "scan_pose": _planar(result.scan_poses[k]),
            "nominal": {"v": float(nominal[0]), "w": float(nominal[1])},
            "applied": {"v": float(applied[0]), "w": float(applied[1])},
            "active": bool(result.active[k]),
            "clearance": float(result.clearance[k]),
            "speed": float(result.speed[k]),
        },
    }
    if result.records:
        messages["/filter"] = _record_message(result.records[k], k, t)
    return messages


def write_log(
    spec: EpisodeSpec, result: EpisodeResult, path: Path | str, lidar: LidarSpec | None = None
) -> Path:
    """Writes the episode's MCAP log (the topics of the module docstring), atomically.

    Args:
        spec: the episode (its robot's arena gives the obstacles' and the LiDAR's heights).
        result: its ``EpisodeResult`` (T steps; ``records`` empty or of length T).
        path: the ``.mcap`` file to write (its folder is created).
        lidar: the sensor the scans came from (the model's ``ValueFunction.spec.lidar``); None:
            the contract's default ``LidarSpec()``.

    Returns:
        ``path``.

    Raises:
        ImportError: without the ``mcap`` package, naming the pip command.
        ValueError: when the result's arrays disagree in length or with the LiDAR.
    """
    try:
        from mcap.writer import Writer
    except ImportError as err:
        raise ImportError(f"write_log needs the mcap package: {INSTALL_HINT}") from err
    lidar = LidarSpec() if lidar is None else lidar
    _check_lengths(result)
    arena = policy_kind(spec.policy).arena(spec)
    scene = replay_scene(spec)
    check_replayable(spec, result, scene)
    clouds = _point_clouds(result, lidar, scan_heights(spec, result, scene))
    articulated = result.qpos is not None and policy_kind(spec.policy).articulated
    joints = _joints(scene) if articulated else []
    root = 0 if not articulated else int(np.flatnonzero(scene.model.body_parentid[1:] == 0)[0]) + 1

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as stream:
            writer = Writer(stream)
            writer.start(profile="", library="ocr-filter sim.viz.log")
            schema_ids = {
                name: writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
                for name, schema in _SCHEMAS.items()
            }
            channels = {
                topic: writer.register_channel(topic, "json", schema_ids[schema])
                for topic, schema in TOPICS.items()
                if (topic != "/filter" or result.records)
                and (topic not in ROBOT_TOPICS or articulated)
                and (topic != "/movers" or result.movers is not None)
            }

            def add(topic: str, nanoseconds: int, message: dict[str, Any]) -> None:
                writer.add_message(channels[topic], nanoseconds, json.dumps(message).encode(), nanoseconds)

            add("/scene", 0, _scene_update(spec, arena))
            if articulated:
                add("/robot/model", 0, _robot_model(scene))
            for k in range(len(result.poses)):
                ns, t = round(k * spec.control_period * 1e9), k * spec.control_period
                stamp = _time(ns)
                messages = _step_messages(result, k, t, stamp)
                for topic in ("/tf", "/robot/pose"):
                    add(topic, ns, messages[topic])
                add("/lidar/points", ns, {"timestamp": stamp, **clouds[k]})
                for topic in ("/control", "/filter"):
                    if topic in messages:
                        add(topic, ns, messages[topic])
                if result.movers is not None:
                    add("/movers", ns, _movers_update(arena, result.movers[k], stamp))
                if articulated:
                    place(scene, result, k)
                    add("/robot/tf", ns, _link_transforms(scene, stamp))
                    position = {name: float(result.qpos[k, address]) for name, address in joints}
                    height = float(scene.data.xpos[root, 2])
                    add(
                        "/robot/joints", ns, {"step": k, "t": t, "position": position, "trunk_height": height}
                    )
            writer.add_metadata("episode", _metadata(spec, result, arena))
            writer.finish()

    return atomic_write(path, write)


def _metadata(spec: EpisodeSpec, result: EpisodeResult, arena: SceneSpec) -> dict[str, str]:
    """The spec and the outcome as strings (MCAP metadata holds string pairs only)."""
    return {
        "planner": spec.planner,
        "policy": spec.policy,
        "filter": spec.filter,
        "obstacles": json.dumps(np.asarray(spec.obstacles, dtype=float).tolist()),
        "walls": json.dumps(spec.walls),
        "start": json.dumps([float(v) for v in spec.start]),
        "goal": json.dumps([float(v) for v in spec.goal]),
        "goal_radius": repr(float(spec.goal_radius)),
        "control_period": repr(float(spec.control_period)),
        "scan_period": repr(float(spec.scan_period)),
        "seed": str(spec.seed),
        "outcome": result.outcome,
        "duration": repr(float(result.duration)),
        "delta": json.dumps(result.delta),
        "obstacle_height": repr(float(arena.obstacle_height)),
        "lidar_height": repr(float(arena.lidar_height)),
    }
