"""The speed of moving obstacles, as a translational disturbance bound for the filter.

The value network was solved for static obstacles. Relative to an obstacle moving with velocity
u, the robot moves by its own dynamics plus -u, so an obstacle of speed ``|u| <= s`` acts as one more
translational disturbance of norm at most s. The filter therefore adds s (m/s) to the bound
dbar_xy that ``DisturbanceEstimator`` estimates from the robot's own motion (paper eq. 13-14);
the network only knows the sum up to the trained ``DeploymentSpec.disturbance_hi[0]``.

``ObstacleSpeed`` is the one interface, with two sources of s:

- ``ConfiguredSpeed``: a deployment's assumption ("people walk at most 1.2 m/s").
- ``ScanMotionEstimator``: a measurement from consecutive scans, the robot's own motion removed
  through the pose estimates the scans were taken at.

Robot-side: numpy, the standard library and ``ocr_vn`` only.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple, Protocol

import numpy as np

from ocr_vn.spec import LidarSpec
from ocr_vn.utils import check_integer

# scans further apart than this (s) are not compared: the history starts again
MAX_SCAN_GAP = 1.0
# the same ranges at times this close (s) are one scan seen again: a caller that derives a scan's
# time from its age (now - age) gets it back a rounding error apart
SAME_TIME = 1e-6
# neighbouring hits closer than ``gap`` + this many ray spacings (at the larger range) lie on one
# surface: one seen at up to 34 degrees of incidence (1 / cos 34 = 1.2) far away, where ``gap`` adds
# little. Looser joins bridge depth jumps (an obstacle in front of a wall), whose chords then read
# the wall revealed behind the obstacle as motion: driving 1.5 s through simulated rooms of boxes
# and circles, 1.5 with a gap of 0.3 m returned up to 1.2 m/s (0.46 in one drive in ten), 1.2 with
# 0.1 m up to 0.9 m/s (0.25)
SPACING_FACTOR = 1.2


class ObstacleSpeed(Protocol):
    """A source of the obstacle speed the filter adds to dbar_xy."""

    def update(self, scan: np.ndarray, scan_pose: np.ndarray, scan_time: float) -> float:
        """m/s (>= 0), the obstacle speed to add to dbar_xy.

        Called once per control step with the latest scan (num_rays,) m, the pose estimate (3,)
        (x m, y m, yaw rad, world frame) it was taken at and its time (s, any clock). Scans arrive
        slower than control steps, so the same scan may come several times: one equal to the last
        (``np.array_equal`` on the ranges, ``scan_time`` within ``SAME_TIME``) adds nothing new.
        """
        ...

    def reset(self) -> None:
        """Forgets every scan seen (after a relocalisation, say)."""
        ...


class ConfiguredSpeed:
    """A fixed obstacle speed: ``speed`` (m/s, finite, >= 0) whatever the scans show."""

    def __init__(self, speed: float):
        if not (math.isfinite(speed) and speed >= 0):
            raise ValueError(f"the obstacle speed must be a finite speed >= 0 in m/s, got {speed}")
        self.speed = float(speed)

    def update(self, scan: np.ndarray, scan_pose: np.ndarray, scan_time: float) -> float:
        """``speed`` (the arguments are those of ``ObstacleSpeed.update``, unread)."""
        return self.speed

    def reset(self) -> None:
        """Nothing to forget: the speed does not depend on the scans."""


class ScanMotionEstimator:
    """The obstacle speed measured from consecutive scans.

    Each scan's hits (range < ``lidar.max_range`` and <= ``max_distance``) become world points,
    from the pose estimate the scan was taken at. Neighbouring rays (cyclically) that both hit lie
    on one surface when their points are closer than ``gap`` + 1.2 ray spacings at their range.
    Each hit of a new scan is measured by its distance to the previous scan's surfaces: their
    chords between neighbouring hits, where each chord may bend up to the arc of the curvature
    at its ends (the circle through a hit and its neighbours), so that a round obstacle sampled at
    new places between its old points does not read as motion. A hit farther than ``max_speed``
    dt (dt: the time between the scans), or nearest to an end of a previous surface (it lies
    beyond what was seen: surface newly revealed, or a lone point), is unmatched. The new scan's
    surfaces are its clusters; a cluster's speed is the low median (the smaller middle value) of
    its matched distances over dt, given ``min_points`` of them, so that one outlier of a
    two-point cluster does not make a speed (in the simulated rooms below, the usual median read
    0.3 m/s in half the static drives, the low one under 0.03); the scan's estimate is the largest
    cluster speed (0 without one). ``update`` returns the largest estimate of the scans of the last
    ``window_time`` s, so a mover hidden for a moment keeps its speed that long.

    What it measures: the component of each surface point's displacement normal to the previous
    surface. An obstacle moving straight at the robot is measured almost fully (a circle of
    radius 0.25 m from 2.5 m: 0.8-1.0 of its speed), one crossing the line of sight only partly
    (the median of the normal component over its visible arc: about 0.2-0.45 of its speed).

    What it cannot give:

    - Before the second scan nothing is known and it returns 0, so the filter works as for static
      obstacles for one scan period; again after ``reset`` and after a scan that comes more than
      1 s after the last or not after it, each of which starts the history again.
    - An obstacle needs ``min_points`` matched hits, and its hits nearest the ends of its previous
      surface do not match: with 100 rays, a circle of radius 0.25 m coming closer reads 0 in 2 %
      of the scans at 2.5 m, 30 % at 3 m and 70 % at 3.5 m (and about 0.94 of its speed
      otherwise).
    - Static surfaces read some speed. Range noise of sigma m adds about sigma / dt (1 cm at 10 Hz:
      0.1 m/s per scan, up to 0.3 m/s in the window), a heading error of e rad about e r / dt at
      range r. Corners and depth jumps between rays add more: driving 1.5 s through simulated
      rooms of boxes and circles without noise, the largest speed returned was under 0.03 m/s in
      half the drives and over 0.2 m/s in one in ten.

    A new scan costs a few (hits x hits) arrays (under a millisecond for 100 rays); a scan that
    comes again costs a comparison.

    Args:
        lidar: the sensor (rays, max range, mounting offset).
        max_speed: m/s (> 0), the fastest obstacle motion to match.
        window_time: s (>= 0), how long a scan's estimate is held.
        max_distance: m (> 0), hits beyond it are ignored.
        gap: m (>= 0), the fixed allowance of the joining rule.
        min_points: the matched hits a cluster needs for a speed (>= 1).

    Attributes:
        last_estimate: m/s, the last scan's estimate (0 before there are two scans).
        last_labels: (num_rays,) int, the last scan's cluster of each ray, -1 for no hit.
        last_speeds: (num_clusters,) m/s, the speed of each of the last scan's clusters, NaN where
            it had fewer than ``min_points`` matched hits (empty before there are two scans).
    """

    def __init__(
        self,
        lidar: LidarSpec,
        max_speed: float = 2.5,
        window_time: float = 0.5,
        max_distance: float = 6.0,
        gap: float = 0.1,
        min_points: int = 2,
    ):
        if not isinstance(lidar, LidarSpec):
            raise ValueError(f"lidar must be a LidarSpec, got {lidar!r}")
        for name, value, unit, zero_allowed in (
            ("max_speed", max_speed, "m/s", False),
            ("window_time", window_time, "s", True),
            ("max_distance", max_distance, "m", False),
            ("gap", gap, "m", True),
        ):
            if not (math.isfinite(value) and (value >= 0 if zero_allowed else value > 0)):
                raise ValueError(
                    f"{name} must be finite and {'>= 0' if zero_allowed else '> 0'} ({unit}), got {value}"
                )
        self.lidar = lidar
        self.max_speed = float(max_speed)
        self.window_time = float(window_time)
        self.max_distance = float(max_distance)
        self.gap = float(gap)
        self.min_points = check_integer("min_points", min_points)
        bearings = lidar.bearings()
        self._cos, self._sin = np.cos(bearings), np.sin(bearings)
        self._next = np.roll(np.arange(lidar.num_rays), -1)  # ray i's neighbours, cyclically
        self._previous = np.roll(np.arange(lidar.num_rays), 1)
        self._spacing = SPACING_FACTOR * 2 * math.pi / lidar.num_rays  # joining distance (m) per m of range
        self._estimates: deque[tuple[float, float]] = deque()  # (scan time s, its estimate m/s)
        self.reset()

    def reset(self) -> None:
        """Forgets every scan: 0 until two more scans are seen."""
        self._scan: np.ndarray | None = None  # the last scan's ranges, to spot it coming again
        self._time = math.nan
        self._surface: _Surface | None = None
        self._estimates.clear()
        self._speed = 0.0
        self.last_estimate = 0.0
        self.last_labels = np.full(self.lidar.num_rays, -1)
        self.last_speeds = np.empty(0)

    def update(self, scan: np.ndarray, scan_pose: np.ndarray, scan_time: float) -> float:
        """m/s, the largest scan estimate of the last ``window_time`` s (see ``ObstacleSpeed.update``)."""
        if abs(scan_time - self._time) <= SAME_TIME and np.array_equal(scan, self._scan, equal_nan=True):
            return self._speed  # a control step between two scans: nothing new
        scan = np.array(scan, dtype=np.float64)  # a copy: the caller may reuse its buffer
        pose = np.asarray(scan_pose, dtype=np.float64)
        if scan.shape != (self.lidar.num_rays,):
            raise ValueError(f"scan must have shape ({self.lidar.num_rays},), got {scan.shape}")
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"scan_pose must be a finite (3,) pose (m, m, rad), got {scan_pose!r}")
        if not math.isfinite(scan_time):
            raise ValueError(f"scan_time must be a finite time in s, got {scan_time}")
        surface = self._surface_of(scan, pose)
        dt = scan_time - self._time  # NaN after a reset
        if self._surface is not None and 0 < dt <= MAX_SCAN_GAP:
            self._estimate(self._surface, surface, dt)
            self._estimates.append((scan_time, self.last_estimate))
            while self._estimates[0][0] < scan_time - self.window_time:
                self._estimates.popleft()
            self._speed = max(estimate for _, estimate in self._estimates)
        else:
            self.reset()
        self._scan, self._time, self._surface = scan, float(scan_time), surface
        return self._speed

    def _surface_of(self, scan: np.ndarray, pose: np.ndarray) -> _Surface:
        """The surfaces of ``scan`` (num_rays,) m taken at ``pose`` (3,), in the world frame."""
        x, y = self.lidar.sensor_positions(pose).tolist()
        c, s = math.cos(pose[2]), math.sin(pose[2])
        cos, sin = c * self._cos - s * self._sin, s * self._cos + c * self._sin  # of pose[2] + bearings
        points = np.stack([x + scan * cos, y + scan * sin], axis=1)
        hits = (scan < self.lidar.max_range) & (scan <= self.max_distance)
        step = points[self._next] - points
        reach = self.gap + self._spacing * np.maximum(scan, scan[self._next])
        joined = hits & hits[self._next] & (np.einsum("ij,ij->i", step, step) < reach * reach)  # i to i + 1
        joined_before = joined[self._previous]  # ray i - 1 to i
        starts = hits & ~joined_before
        num_surfaces = int(np.count_nonzero(starts))
        if num_surfaces:
            # rays before the first start continue the last surface across ray 0: -1 % n = n - 1
            labels = (np.cumsum(starts) - 1) % num_surfaces
        else:  # every ray hits and joins the next: one surface all around
            labels, num_surfaces = np.zeros(len(scan), dtype=np.int64), int(hits.any())
        labels[~hits] = -1
        rank = np.cumsum(hits) - 1  # each ray's index among the hits
        following = np.where(joined, rank[self._next], rank)[hits]
        preceding = np.where(joined_before, rank[self._previous], rank)[hits]
        start = points[hits]
        chord = start[following] - start
        before = start - start[preceding]
        length = np.sqrt(np.einsum("ij,ij->i", chord, chord))
        # the left normal: towards the sensor, as the rays turn anticlockwise; 0 for a lone point
        normal = chord[:, ::-1] * (np.array([-1.0, 1.0]) / np.maximum(length, 1e-12)[:, None])
        # each inner hit's curvature (1/m, > 0 bulging towards the sensor): of the circle through it
        # and its two neighbours, 2 sin(turn) / |neighbour to neighbour|
        inner = (joined & joined_before)[hits]
        cross = before[:, 0] * chord[:, 1] - before[:, 1] * chord[:, 0]
        across = before + chord
        product = np.sqrt(np.einsum("ij,ij->i", before, before) * np.einsum("ij,ij->i", across, across))
        curvature = np.where(inner, -2 * cross / np.where(inner, product * length, 1.0), 0.0)
        # a chord's: the mean of its ends' where known
        known = inner + inner[following].astype(np.int64)
        arcs = (curvature + curvature[following]) / np.maximum(known, 1)
        return _Surface(start, chord, following, normal, ~inner, arcs, labels, num_surfaces)

    def _estimate(self, old: _Surface, new: _Surface, dt: float) -> None:
        """Sets ``last_labels``, ``last_speeds`` and ``last_estimate`` for the surfaces ``new`` of a
        scan taken dt s after the one of ``old``."""
        distance, beyond = _distances(new.start, old)
        matched = ~beyond & (distance <= self.max_speed * dt)
        surface, distance = new.labels[new.labels >= 0][matched], distance[matched]
        distance = distance[np.lexsort((distance, surface))]  # by surface, then by distance
        counts = np.bincount(surface, minlength=new.num_surfaces)
        first = np.cumsum(counts) - counts
        enough = counts >= self.min_points
        low_median = (first + (counts - 1) // 2)[enough]
        self.last_labels = new.labels
        self.last_speeds = np.full(new.num_surfaces, np.nan)
        self.last_speeds[enough] = distance[low_median] / dt
        self.last_estimate = float(self.last_speeds[enough].max()) if enough.any() else 0.0


class _Surface(NamedTuple):
    """A scan's surfaces in the world frame: n hits, each the start of one segment (a chord of the
    surface to the next hit, or a lone point's own, of length 0)."""

    start: np.ndarray  # (n, 2) m, the hits
    chord: np.ndarray  # (n, 2) m, from a hit to the hit its segment ends at
    following: np.ndarray  # (n,) int, that hit
    normal: np.ndarray  # (n, 2) the chord's unit normal towards the sensor (0 for a lone point)
    open: np.ndarray  # (n,) bool, the hit ends its surface (or is a lone point)
    curvature: np.ndarray  # (n,) 1/m, of the arc each chord stands for (> 0 bulging towards the sensor)
    labels: np.ndarray  # (num_rays,) int, each ray's surface, -1 for no hit
    num_surfaces: int


def _distances(points: np.ndarray, surface: _Surface) -> tuple[np.ndarray, np.ndarray]:
    """The distance (m,) in m of each of ``points`` (m, 2) to ``surface``, and whether its nearest
    point there is an open end of it (the point lies beyond the surface seen); inf and True where
    the surface is empty.

    Between two hits the surface may lie anywhere from its chord to the arc of the chord's
    curvature: to second order, the chord point at fraction t moved by curvature * length^2 *
    t (1 - t) / 2 along the chord's normal. A point within that band is at its distance along the
    chord from it, 0 between the chord's ends.
    """
    if not len(surface.start):
        return np.full(len(points), np.inf), np.ones(len(points), dtype=bool)
    chord_x, chord_y = surface.chord[:, 0], surface.chord[:, 1]
    length2 = chord_x * chord_x + chord_y * chord_y
    inverse = np.divide(1.0, length2, out=np.zeros_like(length2), where=length2 > 0)
    # (m, n) arrays, updated in place: this is most of a scan's work
    ex = points[:, 0:1] - surface.start[:, 0]
    ey = points[:, 1:2] - surface.start[:, 1]
    t = ex * chord_x
    t += ey * chord_y
    t *= inverse
    np.clip(t, 0.0, 1.0, out=t)
    ex -= t * chord_x  # now from the chord's nearest point
    ey -= t * chord_y
    normal = ex * surface.normal[:, 0]
    normal += ey * surface.normal[:, 1]
    bulge = t - t * t
    bulge *= surface.curvature * length2 / 2
    # the normal offset from the band between chord and arc (0 inside it) replaces the chord's
    outside = normal - np.clip(normal, np.minimum(bulge, 0.0), np.maximum(bulge, 0.0))
    squared = ex * ex
    squared += ey * ey
    squared += outside * outside
    squared -= normal * normal
    nearest = np.argmin(squared, axis=1)
    rows = np.arange(len(points))
    at = t[rows, nearest]
    beyond = ((at == 0.0) & surface.open[nearest]) | ((at == 1.0) & surface.open[surface.following[nearest]])
    return np.sqrt(np.maximum(squared[rows, nearest], 0.0)), beyond
