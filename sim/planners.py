"""Nominal high-level planners (paper section VI-A1; docs/benchmark.md).

Each planner maps what the robot knows (its pose estimate, the latest scan and the pose it was taken
at) to a twist command (v m/s, w rad/s) in the control box; none of them knows the safety filter exists.

- ``NVE``: the naive goal-seeker of paper VI-A1: v = v_max while the heading error is at most
  pi/2 (else v_min), w = w_max (or w_min) times min(|error| / p_theta_max, 1), p_theta_max = pi/4.
- ``HMN``: a scripted collision-seeking operator standing in for the paper's adversarial human:
  it steers at the nearest obstacle (it is told the obstacles) at full speed. It has no goal, so
  the benchmark scores it by collisions and interventions, not by success.
- ``PS``: predictive sampling: 1,000 control sequences of 20 steps (0.2 s each, a 4 s horizon),
  Gaussian around the best sequence of the previous step, rolled out through the unicycle model
  over an occupancy grid built online from the scans, with a large cost on collisions. Each scan
  is mapped at the pose it was taken at: at a replan the latest scan is up to 0.08 s old (10 Hz
  scans, 50 Hz control), and mapped at the pose of the call instead, a robot turning at 2 rad/s
  smears every obstacle by up to 0.16 rad (0.5 m at 3 m range), which closes gaps in the map and
  turns PS in circles until the episode times out (as OCR with PS did on the Go1).
- ``ABS``: ABS-Agile, the learned goal-reaching policy of the ABS baseline
  (``sim.abs_baseline.runtime.AgilePolicy``), from the folder ``EpisodeSpec.abs_dir``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from ocr_vn.spec import ControlBox, DeploymentSpec, LidarSpec
from ocr_vn.utils import wrap_angle
from sim.abs_baseline.runtime import AgilePolicy
from sim.types import EpisodeSpec, Planner


def steer(
    pose: np.ndarray, target: np.ndarray, box: ControlBox, drive_within: float, turn_saturation: float
) -> np.ndarray:
    """The twist (2,) that turns towards ``target`` (2,) m from ``pose`` (3,).

    v = v_max while |heading error| <= ``drive_within`` rad, else v_min; w = w_max (error > 0) or
    w_min (error <= 0) times min(|error| / ``turn_saturation``, 1) (paper VI-A1's NVE law).
    """
    error = float(wrap_angle(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2]))
    scale = min(abs(error) / turn_saturation, 1.0)
    w = (box.w[1] if error > 0 else box.w[0]) * scale
    v = box.v[1] if abs(error) <= drive_within else box.v[0]
    return np.array([v, w])


class NaiveGoalSeeker:
    """NVE (paper VI-A1): drive while the goal is ahead (|error| <= pi/2), turn rate saturating at
    p_theta_max = pi/4."""

    def __init__(self, goal: np.ndarray, box: ControlBox, p_theta_max: float = math.pi / 4):
        self.goal, self.box, self.p_theta_max = np.asarray(goal, dtype=float), box, p_theta_max

    def __call__(self, pose: np.ndarray, scan: np.ndarray, scan_pose: np.ndarray | None = None) -> np.ndarray:
        return steer(pose, self.goal, self.box, math.pi / 2, self.p_theta_max)


class CollisionSeeker:
    """HMN: aims at the nearest obstacle's centre, at full speed once within pi/4 of it.

    The turn rate saturates at 1 rad of error: on the default box (w_max = 2 rad/s) the gain-2 law
    the benchmark has always used for HMN.
    """

    def __init__(self, obstacles: np.ndarray, box: ControlBox, p_theta_max: float = math.pi / 4):
        self.obstacles, self.box, self.p_theta_max = np.asarray(obstacles, dtype=float), box, p_theta_max

    def __call__(self, pose: np.ndarray, scan: np.ndarray, scan_pose: np.ndarray | None = None) -> np.ndarray:
        gaps = np.hypot(*(self.obstacles[:, :2] - pose[:2]).T) - self.obstacles[:, 2]
        return steer(pose, self.obstacles[int(np.argmin(gaps)), :2], self.box, self.p_theta_max, 1.0)


class OccupancyGrid:
    """Cells hit by any scan so far, inflated by the robot's radius for collision checks.

    Args:
        lo, hi: (2,) corners of the mapped square (m).
        resolution: cell size (m).
        inflation: radius (m) within which a state next to a hit counts as colliding.

    Attributes:
        blocked: (nx, ny) bool, the map's cells.
        padded: (nx + 2, ny + 2) bool, the map inside a free border of one cell (what lookups read).
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, resolution: float, inflation: float):
        self.lo, self.resolution = np.asarray(lo, dtype=float), resolution
        self.shape = tuple(np.ceil((np.asarray(hi) - self.lo) / resolution).astype(int))
        # a free border of one cell round the map: a lookup clips into it instead of testing bounds
        self.padded = np.zeros((self.shape[0] + 2, self.shape[1] + 2), dtype=bool)
        self.blocked = self.padded[1:-1, 1:-1]  # a view: marking it marks the padded grid
        reach = int(math.ceil(inflation / resolution))
        dx, dy = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1), indexing="ij")
        keep = np.hypot(dx, dy) * resolution <= inflation
        self._stencil = np.stack([dx[keep], dy[keep]], axis=-1).astype(np.int64)

    def add_scan(self, pose: np.ndarray, scan: np.ndarray, lidar: LidarSpec) -> None:
        """Marks the inflated cells around every hit (readings below max_range)."""
        hits = scan < lidar.max_range
        if not np.any(hits):
            return
        sensor = lidar.sensor_positions(pose)
        angles = pose[2] + lidar.bearings()[hits]
        points = sensor + scan[hits, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        cells = np.floor((points - self.lo) / self.resolution).astype(np.int64)
        _mark(self.blocked, cells, self._stencil)

    def occupied(self, points: np.ndarray) -> np.ndarray:
        """(...,) whether points (..., 2) fall in a blocked cell (outside the map: free)."""
        return self.occupied_xy(points[..., 0], points[..., 1])

    def occupied_xy(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """``occupied`` for the points' x (...) and y (...) coordinates given apart (m), in their
        own float type (the planner's rollouts are float32)."""
        index = []
        for coordinate, lo, cells in zip((px, py), self.lo, self.padded.shape, strict=True):
            scaled = (coordinate - coordinate.dtype.type(lo)) * coordinate.dtype.type(1 / self.resolution)
            # cell i of the map is padded cell i + 1; everything outside lands on the free border
            index.append(np.clip(np.floor(scaled) + 1, 0, cells - 1).astype(np.intp))
        return self.padded.ravel()[index[0] * self.padded.shape[1] + index[1]]


@numba.njit(cache=True)
def _mark(blocked: np.ndarray, cells: np.ndarray, stencil: np.ndarray) -> None:
    """Marks ``blocked`` (nx, ny) True at every cell (n, 2) plus every offset of ``stencil`` (m, 2)
    that lies inside the map."""
    nx, ny = blocked.shape
    for i in range(len(cells)):
        for j in range(len(stencil)):
            x, y = cells[i, 0] + stencil[j, 0], cells[i, 1] + stencil[j, 1]
            if 0 <= x < nx and 0 <= y < ny:
                blocked[x, y] = True


def standard_normal_planes(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """float32 standard normal draws of ``(2, *shape)`` by the Box-Muller transform: plane 0 the
    radius times the cosine of the angle, plane 1 times its sine (two independent normals per pair
    of uniforms). About 3x faster here than ``Generator.standard_normal``'s float32 ziggurat."""
    uniform = rng.random((2, *shape), dtype=np.float32)
    radius = np.sqrt(np.float32(-2.0) * np.log1p(-uniform[0]))  # 1 - u in (0, 1]: a finite log
    angle = np.float32(2.0 * math.pi) * uniform[1]
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)])


class SharedDraws:
    """PS's sampler draws, made once for every planner seeded alike (a bounded memo).

    A planner's k-th replan draws ``standard_normal_planes(default_rng(seed), shape)``'s k-th
    planes, a pure function of (seed, shape, k); the benchmark seeds PS by the scene, so each
    replan's planes serve the scene's every filter and policy (14 episodes that replan together
    in lockstep), and the sampler, a tenth of a lockstep batch's time, runs once for all of them.
    The planes are read-only; a planner whose generator lags behind the requested replan (its
    planes were served from here) draws and drops the missing ones first, so any order of
    requests gets every planner its own stream.

    Args:
        entries: the most planes kept (least recently used dropped first); 160 kB each at 1,000
            x 20.
    """

    def __init__(self, entries: int = 64):
        self.entries = entries
        self._planes: OrderedDict[tuple, np.ndarray] = OrderedDict()

    def planes(
        self, seed: int, rng: np.random.Generator, drawn: int, replan: int, shape: tuple[int, int]
    ) -> tuple[np.ndarray, int]:
        """The (2, *shape) float32 planes of replan ``replan`` and the caller's new count of drawn
        planes; ``rng`` is the caller's generator (``default_rng(seed)``), ``drawn`` the planes it
        has drawn so far (at most ``replan``)."""
        key = (seed, shape, replan)
        planes = self._planes.get(key)
        if planes is not None:
            self._planes.move_to_end(key)
            return planes, drawn
        for _ in range(replan - drawn):
            standard_normal_planes(rng, shape)
        planes = standard_normal_planes(rng, shape)
        planes.flags.writeable = False
        self._planes[key] = planes
        if len(self._planes) > self.entries:
            self._planes.popitem(last=False)
        return planes, replan + 1


SHARED_DRAWS = SharedDraws()


class PredictiveSampling:
    """PS over an online occupancy grid (paper VI-A1 settings by default).

    Args:
        goal: (2,) m.
        box: the control box.
        lidar: the sensor (to map the scans).
        robot_radius: m, the map's inflation.
        samples: sequences per step (1,000).
        steps: steps per sequence (20), each ``step_time`` long (0.2 s).
        sigma: standard deviation of the sampled controls, in units of the box's half-width.
        collision_cost: added per colliding step (1e9).
        seed: the sampler's seed.
        replan_every: calls between replans (the first control of the plan is held in between);
            3 at a 50 Hz control rate replans at about 17 Hz.
    """

    def __init__(
        self,
        goal: np.ndarray,
        box: ControlBox,
        lidar: LidarSpec,
        robot_radius: float,
        samples: int = 1000,
        steps: int = 20,
        step_time: float = 0.2,
        sigma: float = 0.5,
        collision_cost: float = 1e9,
        seed: int = 0,
        map_lo: tuple[float, float] = (-7.0, -7.0),
        map_hi: tuple[float, float] = (7.0, 7.0),
        replan_every: int = 3,
    ):
        if samples < 1 or steps < 1:
            raise ValueError(
                f"PS needs at least one sample and one step, got samples {samples}, steps {steps}"
            )
        self.goal, self.box, self.lidar = np.asarray(goal, dtype=float), box, lidar
        self.samples, self.steps, self.step_time = samples, steps, step_time
        self.sigma, self.collision_cost = sigma, collision_cost
        self.seed, self.rng = seed, np.random.default_rng(seed)
        self._replans = self._drawn = 0  # replans made; planes this planner's generator has drawn
        self.map = OccupancyGrid(np.array(map_lo), np.array(map_hi), 0.1, robot_radius)
        # the rollouts run in float32 (half the memory traffic of float64; a plan needs no more), on
        # planes (2, steps, samples) of v then w, time-major, so that every array operation (the
        # cumulative sums over time included) runs along the long axis of samples
        self._box = box.lo, box.hi
        self._lo, self._hi = (bound.astype(np.float32) for bound in self._box)
        self._spread = (sigma * (box.hi - box.lo) / 2).astype(np.float32)
        # seeded at the centre of the control range, then warm-started with the best sequence
        self.best = np.repeat(((self._lo + self._hi) / 2)[:, None], steps, axis=1)[..., None]  # (2, steps, 1)
        self.replan_every, self._calls = replan_every, 0
        self._mapped = b""  # the (pose, scan) last mapped: a scan outlives replans (10 Hz to 17 Hz)

    def rollout_cost(self, pose: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Cost (N,) of control sequences, speeds ``v`` and turn rates ``w`` (steps, N), from
        ``pose`` through the unicycle model: the summed distance to the goal plus
        ``collision_cost`` per step in a blocked cell.

        The rollout runs in the controls' float type; the cost is float64, so that the collision
        count and the distance stay apart (1e9 + 50 m is not representable in float32). The
        headings' cosines and sines are numpy's; the rest runs in one compiled pass
        (``_unicycle_cost``) with the same floating-point operations in the same order as the
        array code it replaced (``tests/test_sim.py`` compares the two to float32 round-off)."""
        real = v.dtype.type
        dt, x0, y0, theta0 = (real(value) for value in (self.step_time, *pose))
        heading = _headings(w, dt, theta0)
        grid = self.map
        return _unicycle_cost(
            v, np.cos(heading), np.sin(heading), dt, x0, y0, real(self.goal[0]), real(self.goal[1]),
            real(grid.lo[0]), real(grid.lo[1]), real(1 / grid.resolution), grid.padded, self.collision_cost,
        )  # fmt: skip

    def __call__(self, pose: np.ndarray, scan: np.ndarray, scan_pose: np.ndarray | None = None) -> np.ndarray:
        """The plan's first twist (2,) from the pose estimate (3,) now; ``scan`` is mapped at the
        pose it was taken at, ``scan_pose`` (3,) (None: at ``pose``, a scan taken now)."""
        self._calls += 1
        if (self._calls - 1) % self.replan_every == 0:
            origin = pose if scan_pose is None else scan_pose
            mapped = np.asarray(origin, dtype=float).tobytes() + np.asarray(scan, dtype=float).tobytes()
            if mapped != self._mapped:  # marking is idempotent: the same scan again changes nothing
                self.map.add_scan(origin, scan, self.lidar)
                self._mapped = mapped
            warm = np.concatenate([self.best[:, 1:], self.best[:, -1:]], axis=1)  # (2, steps, 1)
            shape = (self.steps, self.samples)
            draws, self._drawn = SHARED_DRAWS.planes(self.seed, self.rng, self._drawn, self._replans, shape)
            self._replans += 1
            candidates = candidate_controls(draws, self._spread, warm[..., 0], self._lo, self._hi)
            best = int(np.argmin(self.rollout_cost(pose, candidates[0], candidates[1])))
            self.best = candidates[..., best : best + 1].copy()
            # the plan's first control (held until the next replan), in float64 and inside the box
            self._twist = np.clip(self.best[:, 0, 0].astype(float), *self._box)
        return self._twist.copy()


@numba.njit(cache=True)
def candidate_controls(
    draws: np.ndarray, spread: np.ndarray, warm: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """PS's candidate controls (2, steps, N): the draws (2, steps, N) times ``spread`` (2,) plus the
    warm start ``warm`` (2, steps), clipped to [``lo``, ``hi``] (2,), and sample 0 the warm start
    itself; every array of the draws' float type, and every operation in it, in the order of the
    array code ``clip(draws * spread + warm, lo, hi)``."""
    planes, steps, samples = draws.shape
    out = np.empty_like(draws)
    for p in range(planes):
        for i in range(steps):
            for j in range(samples):
                out[p, i, j] = min(max(draws[p, i, j] * spread[p] + warm[p, i], lo[p]), hi[p])
            out[p, i, 0] = warm[p, i]  # the previous plan, shifted, is always a candidate
    return out


@numba.njit(cache=True)
def _headings(w: np.ndarray, dt: np.floating, theta0: np.floating) -> np.ndarray:
    """The heading (steps, N) during each step of turn rates ``w`` (steps, N), before its own turn:
    theta0, then (w_0 + ... + w_{i-1}) dt + theta0, for scalars ``dt`` (s) and ``theta0`` (rad) of
    w's float type (the cumulative sum row by row, then the product, then the sum, as the array
    code rounds them)."""
    steps, samples = w.shape
    heading = np.empty_like(w)
    turned = w[0].copy()
    for j in range(samples):
        heading[0, j] = theta0
    for i in range(1, steps):
        for j in range(samples):
            heading[i, j] = turned[j] * dt + theta0
            turned[j] += w[i, j]
    return heading


@numba.njit(cache=True, inline="always")
def _floor(value: float) -> int:
    """floor(value) as an integer, inline (numba's ``math.floor`` calls the C library's, which
    keeps the loop around it from vectorising)."""
    whole = np.int64(value)  # towards zero
    return whole - (value < whole)


@numba.njit(cache=True)
def _unicycle_cost(
    v: np.ndarray, cos: np.ndarray, sin: np.ndarray, dt: float, x0: float, y0: float, gx: float, gy: float,
    lo_x: float, lo_y: float, per_cell: float, padded: np.ndarray, collision_cost: float,
) -> np.ndarray:  # fmt: skip
    """``PredictiveSampling.rollout_cost`` after the headings: cost (N,) float64 of speeds ``v`` and
    headings' ``cos``, ``sin`` (steps, N), every operation in their float type, in the order of the
    array code (cumulative sums row by row, the start added after, the distance summed over time in
    float32, map cells by ``OccupancyGrid.occupied_xy``'s floor, shift and clip)."""
    steps, samples = v.shape
    last_x, last_y = padded.shape[0] - 1, padded.shape[1] - 1
    columns = padded.shape[1]
    cells = padded.ravel()
    sum_x, sum_y, distance = np.zeros_like(v[0]), np.zeros_like(v[0]), np.zeros_like(v[0])
    cell = np.empty(samples, dtype=np.int64)
    hits = np.zeros(samples, dtype=np.int64)
    for i in range(steps):  # time outside, samples inside: the inner loops run along memory
        for j in range(samples):  # the arithmetic (no lookups: it vectorises)
            step = v[i, j] * dt
            # row 0 of a cumulative sum is the value itself (0 + a == a, so the sums start at zero)
            sum_x[j] += step * cos[i, j]
            sum_y[j] += step * sin[i, j]
            x, y = sum_x[j] + x0, sum_y[j] + y0
            dx, dy = x - gx, y - gy
            distance[j] += np.sqrt(dx * dx + dy * dy)
            # floor, shift by the border, clip: on whole numbers, occupied_xy's float32 steps
            cx = min(max(_floor((x - lo_x) * per_cell) + 1, 0), last_x)
            cy = min(max(_floor((y - lo_y) * per_cell) + 1, 0), last_y)
            cell[j] = cx * columns + cy
        for j in range(samples):
            hits[j] += cells[cell[j]]
    cost = np.empty(samples)
    for j in range(samples):
        cost[j] = np.float64(distance[j]) + collision_cost * hits[j]
    return cost


@dataclass(frozen=True)
class PlannerKind:
    """A registered planner.

    Attributes:
        build: (episode spec, deployment contract) -> a ``sim.types.Planner``.
        has_goal: whether it seeks the goal (its success rate means something).
    """

    build: Callable[[EpisodeSpec, DeploymentSpec], Planner]
    has_goal: bool = True


def _predictive_sampling(spec: EpisodeSpec, deployment: DeploymentSpec) -> PredictiveSampling:
    return PredictiveSampling(
        np.asarray(spec.goal, dtype=float),
        deployment.control,
        deployment.lidar,
        spec.robot_radius,
        seed=spec.seed,
    )


def _naive(spec: EpisodeSpec, deployment: DeploymentSpec) -> NaiveGoalSeeker:
    return NaiveGoalSeeker(np.asarray(spec.goal, dtype=float), deployment.control)


def _collision_seeker(spec: EpisodeSpec, deployment: DeploymentSpec) -> CollisionSeeker:
    return CollisionSeeker(spec.obstacles, deployment.control)


def _agile(spec: EpisodeSpec, deployment: DeploymentSpec) -> AgilePolicy:
    if spec.abs_dir is None:
        raise ValueError(
            "planner 'ABS' needs the trained ABS folder (benchmark.abs_dir; python -m sim.abs_baseline)"
        )
    hold = max(1, round(spec.scan_period / spec.control_period))
    return AgilePolicy(
        spec.abs_dir, np.asarray(spec.goal, dtype=float), deployment.control, spec.control_period, hold
    )


PLANNERS: dict[str, PlannerKind] = {
    "PS": PlannerKind(_predictive_sampling),
    "NVE": PlannerKind(_naive),
    "HMN": PlannerKind(_collision_seeker, has_goal=False),
    "ABS": PlannerKind(_agile),
}


def planner_kind(name: str) -> PlannerKind:
    """The planner registered as ``name``; a ValueError lists the available ones."""
    if name not in PLANNERS:
        raise ValueError(f"planner {name!r} not found; available: {sorted(PLANNERS)}")
    return PLANNERS[name]
