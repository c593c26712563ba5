"""An episode's video: the MuJoCo replay beside a panel of what the filter saw and decided.

``write_video(spec, result, path)`` rebuilds the episode's scene (the robot's own, in its own
arena: ``sim.viz.body.replay_scene``, so the Go1 walks among its 1 m obstacles), replays the robot
as it was (``sim.viz.body.place``: the disc from its true poses, the Go1 from its recorded joint
trajectory ``EpisodeResult.qpos``, legs, trunk height and attitude) and renders each frame
off-screen with ``mujoco.Renderer`` (``MUJOCO_GL=egl``, set by ``sim/__init__``, or osmesa);
frames are taken every 1/fps s of sim time, so the video plays in real time. Markers are MuJoCo
geoms added to the renderer's scene (``mjv_initGeom``, ``mjv_connector``) after ``update_scene``:

- the goal: a translucent gold disc of ``goal_radius``;
- the trail so far: green where the nominal twist was applied, red where the filter replaced it
  (the colours of ``plot_episode`` and the paper's Fig. 4);
- the latest scan's rays from the sensor at the pose estimate the scan was taken at, at the height
  the sensor scanned from (``sim.viz.body.scan_heights``: the disc's mid-height; the Go1's trunk-
  mounted LiDAR, about 0.37 m, bobbing with the gait): orange lines ending in a dot where the ray
  hit an obstacle, faint grey lines where it read ``max_range``.

The robot is the scene's own: the blue disc, or the Go1's collision geoms (a blue trunk, dark legs).
Cameras: ``"arena"`` is fixed and frames the obstacles, the walls, the start, the goal and the
whole path; ``"follow"`` keeps the robot in the centre at a fixed distance and orientation
(``FOLLOW_DISTANCE`` from the disc, ``ARTICULATED_FOLLOW_DISTANCE`` from the Go1, close enough to
watch the trot).

The side panel (matplotlib, drawn once per video; each frame only paints a cursor into a copy of
it) shows over the episode's time, with the active steps shaded red: V_psi with delta and the
clearance (m); the estimated disturbance bound (dbar_xy m/s, dbar_theta rad/s); the nominal and
applied linear (m/s) and angular (rad/s) speeds. Filters without records (``none``, ``cbf``)
show the clearance and the twists only.

Cost: nothing unless ``write_video`` (or ``render_frames``) is called; ``run_episode`` and the
benchmark never import this module. Rendering is in software on a machine without a GPU (EGL on
llvmpipe), so shadows and multisampling are off for the replay: about 1 s per second of episode
at the defaults (25 fps, 640 x 480 view plus a 400 px panel) on the 2 shared cores of the dev
machine, 40 ms a frame, most of it ``mjr_render`` and ``mjr_readPixels``; the panel costs one
matplotlib draw per video. The Go1's replay takes about a quarter longer than the same poses as a
disc (its 30 geoms and the closer follow camera: 16.6 against 13.3 s for the frames of a 10 s
episode, alternated in one process on the loaded dev machine).
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ocr_vn.spec import LidarSpec
from ocr_vn.utils import atomic_write, check_integer
from sim.arena import WALL_THICKNESS
from sim.lidar import scan_points
from sim.robots import policy_kind
from sim.types import EpisodeResult, EpisodeSpec, Scene
from sim.viz.body import check_replayable, place, replay_scene, scan_heights

CAMERAS = ("arena", "follow")
NOMINAL_RGBA = np.array([0.1, 0.7, 0.2, 1.0], dtype=np.float32)
FILTERED_RGBA = np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32)
HIT_RGBA = np.array([1.0, 0.5, 0.0, 0.9], dtype=np.float32)
MISS_RGBA = np.array([0.55, 0.55, 0.55, 0.3], dtype=np.float32)
GOAL_RGBA = np.array([1.0, 0.75, 0.0, 0.6], dtype=np.float32)
TRAIL_RADIUS = 0.04  # m
HIT_RADIUS = 0.05  # m
RAY_WIDTH = 1.5  # px
ELEVATION = -65.0  # deg, both cameras look down at this angle, x to the right
FOLLOW_DISTANCE = 9.0  # m, the follow camera's distance to the disc robot
# m, to an articulated robot: the Go1's 0.65 m body spans about 85 of 640 px, its legs several px wide
ARTICULATED_FOLLOW_DISTANCE = 4.5
ARENA_MARGIN = 0.5  # m around everything the arena camera frames
ARENA_FILL = 0.92  # the framed points stay within this fraction of the half-width and half-height


def frame_steps(steps: int, control_period: float, fps: int) -> np.ndarray:
    """(F,) the control step shown in each frame: frames every 1/fps s of the T steps' sim time.

    Args:
        steps: T, the episode's control steps.
        control_period: s per step.
        fps: frames per second of sim time.
    """
    frames = max(1, math.ceil(steps * control_period * fps - 1e-9))
    return np.minimum(np.floor(np.arange(frames) / (fps * control_period) + 1e-9).astype(int), steps - 1)


def _camera(lookat: np.ndarray, distance: float) -> mujoco.MjvCamera:
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance, camera.azimuth, camera.elevation = distance, 90.0, ELEVATION
    return camera


def project(
    points: np.ndarray, lookat: np.ndarray, distance: float, fovy: float, aspect: float
) -> np.ndarray:
    """Normalised image coordinates of world points seen by ``_camera(lookat, distance)``.

    The free camera's frame as MuJoCo builds it (``mjv_cameraFrame``) with azimuth 90 deg and
    ``ELEVATION``, and a pinhole of vertical field of view ``fovy``.

    Args:
        points: (n, 3) world points (m).
        lookat: (3,) the point the camera looks at (m).
        distance: m from ``lookat``.
        fovy: the vertical field of view (deg).
        aspect: width / height of the image.

    Returns:
        (n, 2) (x right, y up), in [-1, 1] inside the image; NaN for points behind the camera.
    """
    azimuth, elevation = math.radians(90.0), math.radians(ELEVATION)
    ca, sa, ce, se = math.cos(azimuth), math.sin(azimuth), math.cos(elevation), math.sin(elevation)
    forward = np.array([ce * ca, ce * sa, se])
    up = np.array([-se * ca, -se * sa, ce])
    right = np.cross(forward, up)
    relative = np.asarray(points, dtype=float) - (np.asarray(lookat, dtype=float) - distance * forward)
    depth = relative @ forward
    half_height = math.tan(math.radians(fovy) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = np.stack([relative @ right / (half_height * aspect), relative @ up / half_height], axis=-1)
        return np.where((depth > 0)[:, None], xy / depth[:, None], np.nan)


def arena_view(
    spec: EpisodeSpec, result: EpisodeResult, fovy: float, aspect: float
) -> tuple[np.ndarray, float]:
    """The arena camera's ``lookat`` (3,) and distance (m): everything in view, as close as that allows.

    The framed points are the top and bottom corners of the bounding box of the obstacles, the
    walls, the start, the goal disc and every pose (each grown by its radius and ``ARENA_MARGIN``);
    they stay within ``ARENA_FILL`` of the image's half-width and half-height.

    Args:
        spec: the episode (obstacles, walls, start, goal).
        result: its ``EpisodeResult`` (the poses, (T, 3)).
        fovy: the vertical field of view (deg), the model's ``vis.global_.fovy``.
        aspect: width / height of the image.
    """
    circles = [np.asarray(spec.obstacles, dtype=float).reshape(-1, 3)]
    circles.append(np.array([[*spec.goal, spec.goal_radius], [*spec.start[:2], spec.robot_radius]]))
    circles.append(np.column_stack([result.poses[:, :2], np.full(len(result.poses), spec.robot_radius)]))
    if spec.walls is not None:
        circles.append(np.array([[0.0, 0.0, float(spec.walls) + WALL_THICKNESS]]))  # outer half-size
    circles = np.concatenate(circles)
    lo = (circles[:, :2] - circles[:, 2:]).min(axis=0) - ARENA_MARGIN
    hi = (circles[:, :2] + circles[:, 2:]).max(axis=0) + ARENA_MARGIN
    top = float(policy_kind(spec.policy).arena(spec).obstacle_height)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (0.0, top)])
    lookat = np.array([*(lo + hi) / 2, 0.0])
    near, far = 0.1, 1e3  # the framed points are in view from ``far``; bisect for the nearest distance
    for _ in range(60):
        middle = math.sqrt(near * far)
        inside = np.abs(project(corners, lookat, middle, fovy, aspect)) <= ARENA_FILL
        near, far = (near, middle) if inside.all() else (middle, far)
    return lookat, far


class _Panel:
    """The side panel, drawn once; ``frame(t)`` paints a cursor at sim time t into a copy."""

    def __init__(self, spec: EpisodeSpec, result: EpisodeResult, width: int, height: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        dpi = 100
        figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        canvas = FigureCanvasAgg(figure)
        axes = figure.subplots(4, 1, sharex=True)
        t = np.arange(len(result.poses)) * spec.control_period
        active = np.asarray(result.active, dtype=bool)
        records = result.records
        value_axes, bound_axes, v_axes, w_axes = axes
        if records:
            value_axes.plot(t, [r.value for r in records], color="k", lw=1, label="V_psi")
            value_axes.plot(t, [r.delta for r in records], color="r", lw=1, ls="--", label="delta")
            bounds = np.array([r.bound for r in records])
            bound_axes.plot(t, bounds[:, 0], color="tab:purple", lw=1, label="dbar_xy m/s")
            bound_axes.plot(t, bounds[:, 1], color="tab:orange", lw=1, label="dbar_theta rad/s")
            bound_axes.legend(loc="upper right", fontsize=6, frameon=False)
        else:
            bound_axes.text(0.5, 0.5, f"no bound: filter '{spec.filter}'", ha="center", va="center",
                            transform=bound_axes.transAxes, fontsize=7)  # fmt: skip
        value_axes.plot(t, result.clearance, color="0.5", lw=1, label="clearance")
        value_axes.legend(loc="upper right", fontsize=6, frameon=False, ncols=3)
        for twist_axes, column, unit in ((v_axes, 0, "v m/s"), (w_axes, 1, "w rad/s")):
            twist_axes.plot(t, result.nominal[:, column], color="tab:green", lw=1, ls="--", label="nominal")
            twist_axes.plot(t, result.applied[:, column], color="k", lw=1, label="applied")
            twist_axes.set_ylabel(unit, fontsize=7)
        v_axes.legend(loc="upper right", fontsize=6, frameon=False, ncols=2)
        value_axes.set_ylabel("m", fontsize=7)
        bound_axes.set_ylabel("bound", fontsize=7)
        w_axes.set_xlabel("t (s)", fontsize=7)
        for ax in axes:
            ax.fill_between(t, 0, 1, where=active, step="post", color="r", alpha=0.15, lw=0,
                            transform=ax.get_xaxis_transform())  # fmt: skip
            ax.tick_params(labelsize=6)
            ax.set_xlim(0.0, max(t[-1], spec.control_period))
        figure.suptitle(
            f"{spec.planner}/{spec.policy} + {spec.filter}: {result.outcome} in {result.duration:.1f} s",
            fontsize=8,
        )
        figure.tight_layout(pad=0.4, h_pad=0.2)
        canvas.draw()
        self.image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        # display coordinates have y up from the bottom; image rows go down from the top
        self._rows = [(height - round(ax.bbox.y1), height - round(ax.bbox.y0)) for ax in axes]
        x0, x1 = (value_axes.transData.transform([(s, 0.0)])[0, 0] for s in value_axes.get_xlim())
        t0, t1 = value_axes.get_xlim()
        self._scale, self._offset = (x1 - x0) / (t1 - t0), x0 - t0 * (x1 - x0) / (t1 - t0)

    def frame(self, t: float) -> np.ndarray:
        """(height, width, 3) uint8: the panel with a 2 px blue cursor at sim time ``t`` (s)."""
        image = self.image.copy()
        column = round(self._scale * t + self._offset)
        for top, bottom in self._rows:
            image[top:bottom, max(column - 1, 0) : column + 1] = (30, 60, 220)
        return image


def _add_geom(scene: mujoco.MjvScene, kind: int, size: np.ndarray, pos: np.ndarray, rgba: np.ndarray) -> None:
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, size, pos, np.eye(3).ravel(), rgba)
    scene.ngeom += 1


def _add_connector(
    scene: mujoco.MjvScene, kind: int, width: float, start: np.ndarray, end: np.ndarray, rgba: np.ndarray
) -> None:
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(geom, kind, width, start, end)
    scene.ngeom += 1


def _check_even(name: str, value: int) -> int:
    value = check_integer(name, value, least=16)
    if value % 2:
        raise ValueError(f"{name} must be an even number of pixels (H.264 in yuv420p), got {value}")
    return value


@dataclass(frozen=True)
class _Markers:
    """What is drawn over the replayed scene: the goal, the trail and the latest scan's rays.

    Attributes:
        goal, goal_size: the goal disc's centre (3,) and MuJoCo cylinder size (3,), m.
        trail: (F, 3) the robot's position at each frame, just above the floor.
        filtered: (F - 1,) whether the filter replaced the nominal twist within each trail segment.
        sensors: (T, 2) the sensor's position at each step's scan (m).
        points, hits: (T, num_rays, 2) the rays' end points (m) and (T, num_rays) whether they hit.
        lidar_heights: (T,) m, the height each step's scan was taken from (``scan_heights``).
    """

    goal: np.ndarray
    goal_size: np.ndarray
    trail: np.ndarray
    filtered: list[bool]
    sensors: np.ndarray
    points: np.ndarray
    hits: np.ndarray
    lidar_heights: np.ndarray

    @classmethod
    def of(
        cls, spec: EpisodeSpec, result: EpisodeResult, steps: np.ndarray, lidar: LidarSpec, scene: Scene
    ) -> _Markers:
        points, hits = scan_points(result.scans, result.scan_poses, lidar)
        return cls(
            goal=np.array([*spec.goal, 0.005]),
            goal_size=np.array([spec.goal_radius, 0.005, 0.0]),
            trail=np.column_stack([result.poses[steps, :2], np.full(len(steps), 0.01)]),
            # a trail segment is red when the filter replaced the nominal twist at any step it spans
            filtered=[
                bool(result.active[a : max(b, a + 1)].any())
                for a, b in zip(steps[:-1], steps[1:], strict=True)
            ],
            sensors=lidar.sensor_positions(result.scan_poses),
            points=points,
            hits=hits,
            lidar_heights=scan_heights(spec, result, scene),
        )

    def draw(self, view: mujoco.MjvScene, index: int, step: int) -> None:
        """Adds frame ``index``'s markers (the scan of control step ``step``) to ``view``."""
        _add_geom(view, mujoco.mjtGeom.mjGEOM_CYLINDER, self.goal_size, self.goal, GOAL_RGBA)
        for j in range(index):
            if np.linalg.norm(self.trail[j + 1] - self.trail[j]) > 1e-6:
                rgba = FILTERED_RGBA if self.filtered[j] else NOMINAL_RGBA
                _add_connector(
                    view, mujoco.mjtGeom.mjGEOM_CAPSULE, TRAIL_RADIUS, self.trail[j], self.trail[j + 1], rgba
                )
        height = self.lidar_heights[step]
        origin = np.array([*self.sensors[step], height])
        for end, hit in zip(self.points[step], self.hits[step], strict=True):
            end = np.array([*end, height])
            _add_connector(
                view, mujoco.mjtGeom.mjGEOM_LINE, RAY_WIDTH, origin, end, HIT_RGBA if hit else MISS_RGBA
            )
            if hit:
                _add_geom(view, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, HIT_RADIUS), end, HIT_RGBA)


def _replay_scene(spec: EpisodeSpec, width: int, height: int) -> Scene:
    """The episode's robot in its arena, lit evenly for software rendering at ``width`` x ``height``."""
    scene = replay_scene(spec)
    model = scene.model
    model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 640), max(height, 480)
    model.vis.headlight.ambient[:], model.vis.headlight.diffuse[:] = 0.35, 0.5  # even light at the edges
    model.vis.quality.offsamples = 0  # multisampling triples software rendering; H.264 blurs the edges anyway
    return scene


def _renderer(model: mujoco.MjModel, width: int, height: int, max_geom: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height, width, max_geom=max_geom)
    except Exception as err:  # no GL context: headless without EGL or OSMesa
        raise RuntimeError(
            f"no OpenGL context for off-screen rendering ({err}); set MUJOCO_GL=egl or osmesa before "
            "mujoco is imported"
        ) from err


def render_frames(
    spec: EpisodeSpec,
    result: EpisodeResult,
    camera: str = "follow",
    fps: int = 25,
    width: int = 640,
    height: int = 480,
    panel_width: int = 400,
    lidar: LidarSpec | None = None,
) -> Generator[np.ndarray, None, None]:
    """The video's frames, one at a time (the arguments are checked before the first).

    Args:
        spec: the episode (its robot's scene and arena: the robot, the obstacles' height).
        result: its ``EpisodeResult`` (T steps; ``qpos`` (T, nq) for an articulated robot).
        camera: one of ``CAMERAS``: "arena" (fixed, everything in view) or "follow" (the robot).
        fps: frames per second of sim time (the video plays in real time).
        width, height: the MuJoCo view in pixels (even numbers).
        panel_width: the side panel's width in pixels (even; 0 for the view alone).
        lidar: the sensor the scans came from (the model's ``ValueFunction.spec.lidar``); None:
            the contract's default ``LidarSpec()``.

    Returns:
        An iterator of (height, width + panel_width, 3) uint8 RGB frames, the view at columns
        [0, width), one per ``frame_steps(T, spec.control_period, fps)``.

    Raises:
        ValueError: an unknown camera, a bad size, or an articulated robot's result without its
            ``qpos``; RuntimeError: no OpenGL context.
    """
    if camera not in CAMERAS:
        raise ValueError(f"camera {camera!r} not found; available: {CAMERAS}")
    fps = check_integer("fps", fps)
    width, height = _check_even("width", width), _check_even("height", height)
    if panel_width != 0:
        panel_width = _check_even("panel_width", panel_width)
    lidar = LidarSpec() if lidar is None else lidar
    steps = frame_steps(len(result.poses), spec.control_period, fps)
    scene = _replay_scene(spec, width, height)
    check_replayable(spec, result, scene)
    markers = _Markers.of(spec, result, steps, lidar, scene)
    renderer = _renderer(scene.model, width, height, scene.model.ngeom + 2 * lidar.num_rays + len(steps) + 8)
    fovy, aspect = float(scene.model.vis.global_.fovy), width / height
    fixed = arena_view(spec, result, fovy, aspect) if camera == "arena" else None
    follow = ARTICULATED_FOLLOW_DISTANCE if policy_kind(spec.policy).articulated else FOLLOW_DISTANCE
    panel = _Panel(spec, result, panel_width, height) if panel_width else None

    def frames() -> Generator[np.ndarray, None, None]:
        try:
            for index, step in enumerate(steps):
                place(scene, result, step)
                mujoco.mj_forward(scene.model, scene.data)  # the lights that follow the robot too
                lookat, distance = (
                    (np.array([*result.poses[step, :2], 0.0]), follow) if fixed is None else fixed
                )
                renderer.update_scene(scene.data, _camera(lookat, distance))
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False  # 4/5 of a frame's rendering
                markers.draw(renderer.scene, index, step)
                image = renderer.render()
                if panel is not None:
                    image = np.concatenate([image, panel.frame(step * spec.control_period)], axis=1)
                yield image
        finally:
            renderer.close()

    return frames()


def closest_frame(
    spec: EpisodeSpec, result: EpisodeResult, fps: int = 25, lidar: LidarSpec | None = None
) -> np.ndarray:
    """The frame of ``render_frames`` (``fps``, the follow camera) at the robot's closest approach to
    anything (the least clearance), the last frame where that step lies past it."""
    closest = int(np.argmin(result.clearance))
    shown = frame_steps(len(result.poses), spec.control_period, fps)
    index = min(int(np.searchsorted(shown, closest)), len(shown) - 1)
    frames = render_frames(spec, result, fps=fps, lidar=lidar)
    try:
        for _ in range(index):
            next(frames)
        return next(frames)
    finally:
        frames.close()


def write_video(
    spec: EpisodeSpec,
    result: EpisodeResult,
    path: Path | str,
    camera: str = "follow",
    fps: int = 25,
    width: int = 640,
    height: int = 480,
    panel_width: int = 400,
    lidar: LidarSpec | None = None,
) -> Path:
    """Writes the episode's MP4 (H.264, yuv420p) atomically: the frames of ``render_frames``.

    Args:
        spec, result, camera, fps, width, height, panel_width, lidar: as ``render_frames``.
        path: the ``.mp4`` file to write (its folder is created).

    Returns:
        ``path``: a video of (height, width + panel_width) pixels at ``fps``, frames streamed to
        ffmpeg as they are rendered (memory stays at one frame).
    """
    import imageio_ffmpeg

    frames = render_frames(spec, result, camera, fps, width, height, panel_width, lidar)

    def write(tmp: Path) -> None:
        encoder = imageio_ffmpeg.write_frames(
            str(tmp), (width + panel_width, height), fps=fps, macro_block_size=1, output_params=["-f", "mp4"]
        )
        encoder.send(None)
        try:
            for frame in frames:
                encoder.send(np.ascontiguousarray(frame))
        finally:
            encoder.close()
            frames.close()

    return atomic_write(path, write)
