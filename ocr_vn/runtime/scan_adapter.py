"""A real LiDAR's scan (the fields of ROS 2 sensor_msgs/LaserScan) as the contract's rays.

The value network reads ``LidarSpec.num_rays`` ranges at the bearings ``LidarSpec.bearings()``
(evenly spaced over 2 pi, from -pi), taken from the contract's sensor position
(``LidarSpec.mounting_offset``; the robot's centre by default). A real LiDAR has its own first
angle, spacing, count, range limits and mounting pose. ``ScanAdapter`` maps one to the other,
conservatively (never farther than what was measured):

- Real ray j at a_j = angle_min + j angle_increment, mounted at (x, y, yaw) in the robot's frame,
  reading r, is the point p = (x, y) + r (cos(a_j + yaw), sin(a_j + yaw)) in the robot's frame.
  Its bearing from the contract's sensor picks the model ray whose sector contains it (ray i's
  sector reaches half-way to its neighbours), and that model ray reads the least distance of the
  points in its sector, clipped to [min_range, max_range]. With an offset the bearing of a point
  depends on its range, so each call sorts the points anew; without one (the real sensor where
  the contract's is) the sectors are fixed in ``__init__``.
- A reading above range_max, or +inf: no return within range_max. The point is taken at
  range_max along the ray: free up to there, unknown beyond (conservative where the model's
  max_range is larger).
- A NaN, or a reading under range_min (invalid; possibly something too close): the model ray the
  real ray looks along (the sector of its point at range_max) reads min_range, as the runtime
  treats faults (``SafetyFilter.clean_scan``), and the reading is counted in ``faults``.
- A model ray with no point in its sector (outside the real field of view, or between the rays
  of a real LiDAR sparser than the model's, whose rays then miss some sectors: see ``covered``)
  reads ``outside``:

  - ``"max_range"`` (the default): as free space. The paper's own corridor deployment reads
    everything outside a front cone as max range (``SafetyFilter(front_cone=...)`` does the
    same). The robots' control boxes have v >= 0, so they never drive backwards into the unseen
    sector, and the scan refreshes while they turn towards it.
  - ``"min_range"``: as an obstacle against the body. Every unseen sector then holds one, so the
    filter intervenes at every step: it is for a robot that can reverse, or must stop when blind.

  A sector only partly inside the real field of view reads what its seen part holds.

What it cannot give: the real sensor sees from where it is mounted, so a model ray may look
through a gap that is closed to the sensor (parallax, which grows with the offset over the
obstacle's distance), and an obstacle narrower than the real rays' spacing can fall between them;
such a model ray reads what the sensor saw around it. tests/test_scan_adapter.py measures the rest
against exact ray casts: within ``range_max * abs(angle_increment)`` of the truth.

Robot-side: numpy and the standard library only.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ocr_vn.spec import LidarSpec

# what a model ray with no real point in its sector reads (module docstring)
OUTSIDE = ("max_range", "min_range")


@dataclass(frozen=True)
class ScanLayout:
    """A real LiDAR's layout, as sensor_msgs/LaserScan gives it.

    Attributes:
        angle_min: the first ray's angle in the sensor's frame, rad.
        angle_increment: rad between consecutive rays; negative for rays listed clockwise.
        count: rays per scan (``len(msg.ranges)``).
        range_min: m; readings under it (and NaN) are invalid.
        range_max: m; readings over it (or +inf) mean no return within range_max.
        offset: the sensor's pose (x m, y m, yaw rad) in the robot's frame (x forward, y left).
    """

    angle_min: float
    angle_increment: float
    count: int
    range_min: float
    range_max: float
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("angle_min", "angle_increment", "range_min", "range_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"scan layout {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        count = self.count
        if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 1:
            raise ValueError(f"scan layout count must be an integer >= 1 (rays), got {count!r}")
        object.__setattr__(self, "count", int(count))
        if self.angle_increment == 0:
            raise ValueError(
                "scan layout angle_increment must be non-zero (rad between rays, negative for "
                f"clockwise rays), got {self.angle_increment}"
            )
        if not 0 <= self.range_min < self.range_max:
            raise ValueError(
                "scan layout ranges must satisfy 0 <= range_min < range_max, got "
                f"[{self.range_min}, {self.range_max}] m"
            )
        offset = tuple(self.offset)
        if (
            len(offset) != 3
            or any(isinstance(v, bool) or not isinstance(v, numbers.Real) for v in offset)
            or not all(math.isfinite(v) for v in offset)
        ):
            raise ValueError(f"scan layout offset must be finite (x m, y m, yaw rad), got {self.offset!r}")
        object.__setattr__(self, "offset", tuple(float(v) for v in offset))

    def angles(self) -> np.ndarray:
        """(count,) the rays' angles in the sensor's frame, rad."""
        return self.angle_min + np.arange(self.count) * self.angle_increment


class ScanAdapter:
    """Maps a real scan (count,) to the model's rays (num_rays,), conservatively (module docstring).

    Attributes:
        layout: the real LiDAR.
        lidar: the contract's LiDAR.
        outside: what a model ray with no real point in its sector reads, one of ``OUTSIDE``.
        faults: the last call's invalid readings (NaN or under range_min).
    """

    def __init__(self, layout: ScanLayout, lidar: LidarSpec, outside: str = "max_range"):
        if outside not in OUTSIDE:
            raise ValueError(f"outside {outside!r} not found; available: {OUTSIDE}")
        self.layout, self.lidar, self.outside = layout, lidar, outside
        x, y, yaw = layout.offset
        # the real sensor's position relative to the contract's, where the model's rays start
        self._x, self._y = x - lidar.mounting_offset[0], y - lidar.mounting_offset[1]
        directions = layout.angles() + yaw
        self._cos, self._sin = np.cos(directions), np.sin(directions)
        self._step = 2 * np.pi / lidar.num_rays
        self._first = float(lidar.bearings()[0])
        self._far = self._sectors(
            self._x + layout.range_max * self._cos, self._y + layout.range_max * self._sin
        )
        # with the real sensor where the contract's is, a point's bearing does not depend on its range
        self._fixed = self._far if self._x == 0 and self._y == 0 else None
        self._fill = lidar.max_range if outside == "max_range" else lidar.min_range
        self._covered = np.zeros(lidar.num_rays, dtype=bool)
        self._covered[self._far] = True
        self._covered.flags.writeable = False
        self.faults = 0

    @property
    def covered(self) -> np.ndarray:
        """(num_rays,) bool: the model rays that some real point fell in at the last call (before
        the first: those a scan of free space covers). The others read ``outside``: the rays
        outside the real field of view and, for a real LiDAR sparser than the model, the rays
        between its rays."""
        return self._covered

    @property
    def unseen(self) -> int:
        """How many model rays no real point fell in at the last call (they read ``outside``)."""
        return int(self.lidar.num_rays - np.count_nonzero(self._covered))

    def _sectors(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """The model ray (intp) whose sector holds each point (px, py) of the contract sensor's frame."""
        bearing = np.arctan2(py, px)
        index = np.floor((bearing - self._first) / self._step + 0.5).astype(np.intp)
        return index % self.lidar.num_rays  # the wrap to the contract's [-pi, pi)

    def __call__(self, ranges: np.ndarray) -> np.ndarray:
        """The model's scan of one real scan.

        Args:
            ranges: (count,) the real readings (m; NaN, +inf and out-of-range values allowed).

        Returns:
            (lidar.num_rays,) float64 ranges in [lidar.min_range, lidar.max_range] m.

        Raises:
            ValueError: ``ranges`` is not (count,): the layout is not this LiDAR's.
        """
        layout = self.layout
        ranges = np.asarray(ranges, dtype=np.float64)
        if ranges.shape != (layout.count,):
            raise ValueError(
                f"expected a scan of shape ({layout.count},) for this layout, got {ranges.shape}: "
                "build the ScanAdapter from this LiDAR's ScanLayout"
            )
        invalid = ~(ranges >= layout.range_min)  # NaN fails the comparison
        # invalid readings at range_max too: their point's sector is the one the ray looks along
        reach = np.where(invalid, layout.range_max, np.minimum(ranges, layout.range_max))
        if self._fixed is None:
            px, py = self._x + reach * self._cos, self._y + reach * self._sin
            sectors, distance = self._sectors(px, py), np.hypot(px, py)
        else:
            sectors, distance = self._fixed, reach
        reading = np.full(self.lidar.num_rays, np.inf)
        np.minimum.at(reading, sectors, np.where(invalid, 0.0, distance))
        covered = reading < np.inf
        reading[~covered] = self._fill
        covered.flags.writeable = False
        self._covered, self.faults = covered, int(np.count_nonzero(invalid))
        return np.clip(reading, self.lidar.min_range, self.lidar.max_range, out=reading)
