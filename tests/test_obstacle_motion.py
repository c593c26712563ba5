"""The obstacle speed sources of ``ocr_vn.runtime.obstacle_motion`` on exact ray casts of circles."""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import numpy as np
import pytest

from ocr_vn.runtime.obstacle_motion import ConfiguredSpeed, ObstacleSpeed, ScanMotionEstimator
from ocr_vn.spec import LidarSpec

LIDAR = LidarSpec()  # 100 rays, 0.2-10 m
PERIOD = 0.1  # s between scans

Circles = list[tuple[float, float, float]]


def ray_cast(lidar: LidarSpec, pose: np.ndarray, circles: Circles) -> np.ndarray:
    """(num_rays,) ranges (m) from the sensor at ``pose`` to the nearest of ``circles`` ((cx, cy, r)
    m), clipped to [min_range, max_range]: max_range for a miss."""
    origin = lidar.sensor_positions(pose)
    angles = pose[2] + lidar.bearings()
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    ranges = np.full(lidar.num_rays, lidar.max_range)
    for cx, cy, radius in circles:
        offset = origin - np.array([cx, cy])
        along = directions @ offset
        discriminant = along * along - (offset @ offset - radius * radius)
        hit = discriminant >= 0
        distance = -along - np.sqrt(np.where(hit, discriminant, 0.0))  # the first crossing
        ranges = np.where(hit & (distance > 0), np.minimum(ranges, distance), ranges)
    return np.clip(ranges, lidar.min_range, lidar.max_range)


def arc(v: float, w: float, heading: float = 0.0) -> Callable[[float], np.ndarray]:
    """The pose (3,) at time t of a unicycle leaving the origin at ``heading`` with twist (v, w)."""

    def pose(t: float) -> np.ndarray:
        theta = heading + w * t
        if w == 0:
            return np.array([v * t * math.cos(heading), v * t * math.sin(heading), theta])
        return np.array(
            [
                v / w * (math.sin(theta) - math.sin(heading)),
                -v / w * (math.cos(theta) - math.cos(heading)),
                theta,
            ]
        )

    return pose


def drive(
    source: ObstacleSpeed,
    pose_at: Callable[[float], np.ndarray],
    circles_at: Callable[[float], Circles],
    scans: int,
    lidar: LidarSpec = LIDAR,
) -> np.ndarray:
    """(scans,) what ``source.update`` returns for a scan every PERIOD s."""
    speeds = []
    for k in range(scans):
        t = k * PERIOD
        pose = pose_at(t)
        speeds.append(source.update(ray_cast(lidar, pose, circles_at(t)), pose, t))
    return np.array(speeds)


def test_configured_speed_returns_its_speed_and_refuses_bad_ones() -> None:
    source = ConfiguredSpeed(1.2)
    pose = np.zeros(3)
    assert source.update(ray_cast(LIDAR, pose, [(2.0, 0.0, 0.3)]), pose, 0.0) == 1.2
    source.reset()
    assert source.update(np.full(LIDAR.num_rays, LIDAR.max_range), pose, 5.0) == 1.2
    assert ConfiguredSpeed(0).speed == 0.0
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=f"obstacle speed .* got {bad}"):
            ConfiguredSpeed(bad)


@pytest.mark.parametrize(
    "source", [ConfiguredSpeed(0.7), ScanMotionEstimator(LIDAR)], ids=lambda s: type(s).__name__
)
def test_every_source_is_finite_non_negative_and_deterministic_after_reset(source: ObstacleSpeed) -> None:
    def circles(t: float) -> Circles:
        return [(2.5 - 0.8 * t, 0.3, 0.3), (1.0, 2.0, 0.5)]

    first = drive(source, arc(1.0, 0.5), circles, 8)
    source.reset()
    again = drive(source, arc(1.0, 0.5), circles, 8)
    assert np.all(np.isfinite(first)) and np.all(first >= 0) and first[-1] > 0
    np.testing.assert_array_equal(first, again)


# circles clear of every path below by 0.5 m or more; (0, -8, 5) is a gently curved wall 3 m to the
# right with a pillar (1, -2.5, 0.3) 0.3 m in front of it, so its scans have depth jumps
STATIC: Circles = [
    (3.0, 1.5, 0.3),
    (4.0, -0.5, 0.5),
    (-2.0, 2.5, 1.0),
    (0.0, -8.0, 5.0),
    (1.0, -2.5, 0.3),
    (-3.0, -1.0, 0.6),
    (0.5, 4.0, 0.25),
]


@pytest.mark.parametrize(
    ("v", "w", "heading"),
    [
        (1.0, 0.0, 0.0),
        (2.0, 0.0, 1.0),
        (2.0, 1.0, 0.0),
        (1.5, 1.5, 0.0),
        (1.0, -2.0, 2.0),
        (2.0, -1.0, 3.5),
        (1.5, -1.5, 4.5),
        (0.0, 2.0, 0.0),
    ],
)
def test_static_circles_read_little_speed_while_the_robot_drives_and_turns(
    v: float, w: float, heading: float
) -> None:
    path = arc(v, w, heading)
    for t in np.arange(15) * PERIOD:  # the scenario itself: the path keeps clear of the circles
        x, y, _ = path(t)
        assert min(math.hypot(x - cx, y - cy) - r for cx, cy, r in STATIC) > 0.5
    estimator = ScanMotionEstimator(LIDAR)
    speeds = drive(estimator, path, lambda t: STATIC, 15)
    # measured: at most 0.034 m/s over these paths; plain chords, without the curvature band, read
    # up to 0.37 m/s (a round obstacle bulges out of the chords between its previous hits)
    assert speeds.max() < 0.1


def test_the_mounting_offset_is_taken_into_account() -> None:
    lidar = LidarSpec(mounting_offset=(0.25, 0.1))
    speeds = drive(ScanMotionEstimator(lidar), arc(0.0, 2.0), lambda t: STATIC, 12, lidar)
    # turning in place at 2 rad/s swings the sensor 0.27 m off the centre by 0.05 m a scan: with the
    # offset ignored this reads 0.51 m/s; measured 0.045 m/s
    assert speeds.max() < 0.15


@pytest.mark.parametrize("speed", [0.5, 1.0])
@pytest.mark.parametrize(
    ("v", "w"), [(0.0, 0.0), (1.0, 0.0), (0.0, 1.5), (1.0, -1.0)], ids=["stand", "drive", "turn", "arc"]
)
@pytest.mark.parametrize("lateral", [0.0, 0.05])
def test_a_circle_coming_head_on_reads_nearly_its_speed(
    speed: float, v: float, w: float, lateral: float
) -> None:
    """A circle of radius 0.25 m from 2.5 m ahead, straight at where the robot started."""
    speeds = drive(ScanMotionEstimator(LIDAR), arc(v, w), lambda t: [(2.5 - speed * t, lateral, 0.25)], 12)
    assert speeds[0] == 0.0  # one scan tells nothing
    # measured 0.79-0.99 of the speed: the normal component of the displacement at the circle's
    # sides is smaller than the speed, and the low median of 3-7 hits leans to the sides
    assert np.all(speeds[1:] >= 0.75 * speed) and np.all(speeds[1:] <= 1.1 * speed)


@pytest.mark.parametrize("speed", [0.5, 1.0])
@pytest.mark.parametrize("start", [-1.0, -0.8])
def test_a_circle_crossing_the_line_of_sight_reads_part_of_its_speed(speed: float, start: float) -> None:
    """A circle of radius 0.5 m crossing 3 m ahead of a standing robot."""
    speeds = drive(ScanMotionEstimator(LIDAR), arc(0.0, 0.0), lambda t: [(3.0, start + speed * t, 0.5)], 16)
    # measured 0.21-0.43 of the speed (median 0.33): only the component normal to the surface
    # shows, about half of it over the visible arc, less what the curvature band takes for the
    # circle's own bulge between hits
    assert np.all(speeds[1:] >= 0.2 * speed) and np.all(speeds[1:] <= 0.6 * speed)


def test_the_fastest_cluster_sets_the_estimate() -> None:
    estimator = ScanMotionEstimator(LIDAR)

    def circles(t: float) -> Circles:
        return [(2.0 - 0.8 * t, 0.0, 0.4), (0.0, 2.5, 0.6)]  # one coming, one still

    drive(estimator, arc(0.0, 0.0), circles, 4)
    moving = estimator.last_labels[np.argmin(np.abs(LIDAR.bearings()))]  # the ray straight ahead
    still = estimator.last_labels[np.argmin(np.abs(LIDAR.bearings() - np.pi / 2))]
    assert moving >= 0 and still >= 0 and moving != still
    assert len(estimator.last_speeds) == 2
    assert estimator.last_speeds[moving] == estimator.last_estimate
    assert estimator.last_estimate == pytest.approx(0.8, rel=0.2)
    assert estimator.last_speeds[still] < 0.05


def test_a_scan_that_comes_again_changes_nothing() -> None:
    def circles(t: float) -> Circles:
        return [(2.5 - t, 0.0, 0.3)]

    once, repeated = ScanMotionEstimator(LIDAR), ScanMotionEstimator(LIDAR)
    path = arc(0.5, 0.5)
    for k in range(8):
        t = k * PERIOD
        scan, pose = ray_cast(LIDAR, path(t), circles(t)), path(t)
        expected = once.update(scan, pose, t)
        assert repeated.update(scan, pose, t) == expected
        for j in range(1, 5):  # control steps at 50 Hz between scans at 10 Hz, the pose estimate moving on
            # the filter passes now - age, at times a rounding error off the scan's own time (14 of
            # these 32: 0.12 - 0.02 != 0.1)
            again = (k * 5 + j) * 0.02 - j * 0.02
            assert repeated.update(scan.copy(), path(t + 0.02 * j), again) == expected
        assert repeated.last_estimate == once.last_estimate
    assert expected > 0.5


def test_the_window_holds_the_largest_estimate_then_forgets_it() -> None:
    estimator = ScanMotionEstimator(LIDAR, window_time=0.25)

    def circles(t: float) -> Circles:  # comes at 1 m/s until 0.4 s, then stands
        return [(2.5 - min(t, 0.4), 0.0, 0.3)]

    speeds, estimates = [], []
    for k in range(9):
        t = k * PERIOD
        speeds.append(estimator.update(ray_cast(LIDAR, np.zeros(3), circles(t)), np.zeros(3), t))
        estimates.append(estimator.last_estimate)
    assert min(estimates[1:5]) > 0.75  # coming
    assert max(estimates[5:]) == 0.0  # standing
    # each returns the largest estimate of the scans of the last 0.25 s: 0.4 s's is held until 0.65 s
    assert speeds[5] == max(estimates[3:6]) and speeds[6] == estimates[4]
    assert max(speeds[7:]) == 0.0


def test_a_gap_in_time_starts_again() -> None:
    estimator = ScanMotionEstimator(LIDAR)

    def scan_at(t: float) -> np.ndarray:
        return ray_cast(LIDAR, np.zeros(3), [(2.5 - t, 0.0, 0.3)])

    pose = np.zeros(3)
    for k in range(4):
        speed = estimator.update(scan_at(k * PERIOD), pose, k * PERIOD)
    assert speed > 0.75
    assert estimator.update(scan_at(1.5), pose, 1.5) == 0.0  # 1.2 s after the last scan
    assert estimator.last_estimate == 0.0 and len(estimator.last_speeds) == 0
    assert estimator.update(scan_at(1.6), pose, 1.6) > 0.75  # the next one compares again
    assert estimator.update(scan_at(1.7), pose, 1.6) == 0.0  # a new scan at the same time
    assert estimator.update(scan_at(1.8), pose, 1.7) > 0.75
    assert estimator.update(scan_at(1.9), pose, 1.5) == 0.0  # the clock went back
    estimator.reset()
    assert estimator.update(scan_at(2.0), pose, 2.0) == 0.0


@pytest.mark.parametrize(
    ("arguments", "name"),
    [
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_speed": math.nan}, "max_speed"),
        ({"window_time": -0.1}, "window_time"),
        ({"window_time": math.inf}, "window_time"),
        ({"max_distance": 0.0}, "max_distance"),
        ({"gap": -0.1}, "gap"),
        ({"min_points": 0}, "min_points"),
        ({"min_points": 1.5}, "min_points"),
        ({"min_points": True}, "min_points"),
        ({"lidar": {"num_rays": 100}}, "lidar"),
    ],
)
def test_bad_arguments_are_refused(arguments: dict, name: str) -> None:
    bad = next(iter(arguments.values()))
    with pytest.raises(ValueError, match=f"{name} must .* got {re.escape(repr(bad))}"):
        ScanMotionEstimator(**{"lidar": LIDAR, **arguments})


def test_bad_scans_are_refused() -> None:
    estimator = ScanMotionEstimator(LIDAR)
    scan, pose = np.full(LIDAR.num_rays, 3.0), np.zeros(3)
    with pytest.raises(ValueError, match=r"scan must have shape \(100,\), got \(99,\)"):
        estimator.update(scan[:99], pose, 0.0)
    with pytest.raises(ValueError, match="scan_pose must be a finite"):
        estimator.update(scan, np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="scan_pose must be a finite"):
        estimator.update(scan, np.array([0.0, math.nan, 0.0]), 0.0)
    with pytest.raises(ValueError, match="scan_time must be a finite time in s, got nan"):
        estimator.update(scan, pose, math.nan)
