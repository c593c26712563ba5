"""The scan adapter (ocr_vn.runtime.scan_adapter): a real LiDAR's layout to the contract's rays."""

from __future__ import annotations

import numpy as np
import pytest

from ocr_vn.runtime import OUTSIDE, ScanAdapter, ScanLayout
from ocr_vn.spec import LidarSpec

# the real LiDAR of the geometry tests: 360 rays over 270 degrees, 0.1-8 m, mounted ahead of the
# centre and turned a little to the left
COUNT, SPAN = 360, 1.5 * np.pi
INCREMENT = SPAN / (COUNT - 1)  # LaserScan: angle_max = angle_min + (count - 1) angle_increment
OFFSET = (0.15, 0.0, 0.05)
LAYOUT = ScanLayout(-0.75 * np.pi, INCREMENT, COUNT, 0.1, 8.0, OFFSET)
SENSOR = np.array(OFFSET[:2])
# the real points of neighbouring rays on one surface lie up to range_max |angle_increment| apart
# (0.105 m): the most a model ray's reading may exceed the truth by where the sensor saw its hit
TOLERANCE = LAYOUT.range_max * abs(LAYOUT.angle_increment)
SCENES = 200


def cast(origin: np.ndarray, angles: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Exact ranges (n,) from origin (2,) along angles (n,) to the nearest circle (cx, cy, r); inf: none."""
    u = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    d = circles[:, :2] - origin
    along = u @ d.T  # (n, circles)
    disc = along**2 - ((d**2).sum(-1) - circles[:, 2] ** 2)
    t = along - np.sqrt(np.maximum(disc, 0.0))  # the nearer root: origins lie outside every circle
    return np.where((disc >= 0) & (t >= 0), t, np.inf).min(axis=-1)


def sector_minimum(bearings: np.ndarray, half: float, circles: np.ndarray) -> np.ndarray:
    """Exact least distance (n,) from the origin to a circle over each sector [b - half, b + half].

    Along a circle's face the range grows away from the circle's centre bearing, so the least is
    D - r where that bearing lies in the sector, and otherwise at one of the sector's ends.
    """
    ends = np.minimum(
        cast(np.zeros(2), bearings - half, circles), cast(np.zeros(2), bearings + half, circles)
    )
    centre = np.arctan2(circles[:, 1], circles[:, 0])
    inside = np.abs((centre[None] - bearings[:, None] + np.pi) % (2 * np.pi) - np.pi) <= half
    facing = np.where(inside, np.hypot(circles[:, 0], circles[:, 1]) - circles[:, 2], np.inf).min(axis=-1)
    return np.minimum(ends, facing)


def scene(rng: np.random.Generator) -> np.ndarray:
    """3-12 circles (cx, cy, r) within 8 m, none within 0.5 m of the robot's disc.

    r >= 0.2 m: at 8 m a circle then spans 2.9 degrees, more than half a model sector plus a real
    spacing, so some real ray in each sector it fills hits it (thinner ones can fall between rays).
    """
    circles: list[tuple[float, float, float]] = []
    count = rng.integers(3, 13)
    while len(circles) < count:
        radius, centre = rng.uniform(0.2, 1.0), rng.uniform(-8.0, 8.0, 2)
        if np.hypot(*centre) >= radius + 0.5:
            circles.append((*centre, radius))
    return np.array(circles)


def real_scan(circles: np.ndarray) -> np.ndarray:
    """The real LiDAR's exact scan (COUNT,) from its mounting pose, as a driver reports it."""
    ranges = cast(SENSOR, LAYOUT.angles() + OFFSET[2], circles)
    ranges[ranges > LAYOUT.range_max] = np.inf
    return ranges


def sensor_sees(truth: np.ndarray, circles: np.ndarray, lidar: LidarSpec) -> np.ndarray:
    """(num_rays,) bool: the model rays whose whole sector, at the true distance ``truth`` (capped at
    what the sensor surely reaches), lies in the real field of view, and whose true hit is visible
    from the sensor. A sensor 0.15 m ahead of the centre sees from elsewhere: a gap the centre
    looks through can be closed to it (parallax), and a sector at the edge of its view half seen."""
    bearings, half = lidar.bearings(), np.pi / lidar.num_rays
    reach = np.minimum(truth, LAYOUT.range_max - np.hypot(*SENSOR))[:, None]
    seen = np.ones(lidar.num_rays, dtype=bool)
    for side in (-half, half, 0.0):  # the hit itself last
        point = reach * np.stack([np.cos(bearings + side), np.sin(bearings + side)], axis=-1) - SENSOR
        angle = np.arctan2(point[:, 1], point[:, 0])
        seen &= np.abs((angle - OFFSET[2] + np.pi) % (2 * np.pi) - np.pi) <= SPAN / 2
    return seen & (cast(SENSOR, angle, circles) >= np.hypot(point[:, 0], point[:, 1]) - 1e-9)


def test_geometry_matches_ray_cast_truth() -> None:
    """Over random scenes, every covered model ray whose truth the sensor saw reads at most the
    truth along its bearing + TOLERANCE, and every covered ray at least the least truth over its
    sector; the mirrored layout and the negated offset break the first bound."""
    lidar = LidarSpec()
    bearings, half = lidar.bearings(), np.pi / lidar.num_rays
    # from the centre, the sensor surely reaches range_max - |offset|; beyond, a no-return point
    # lies up to range_max + |offset| away
    near, far = LAYOUT.range_max - np.hypot(*SENSOR), LAYOUT.range_max + np.hypot(*SENSOR)
    adapter = ScanAdapter(LAYOUT, lidar)
    wrong = {
        "mirrored": ScanAdapter(ScanLayout(0.75 * np.pi, -INCREMENT, COUNT, 0.1, 8.0, OFFSET), lidar),
        "negated offset": ScanAdapter(
            ScanLayout(-0.75 * np.pi, INCREMENT, COUNT, 0.1, 8.0, (-0.15, 0.0, -0.05)), lidar
        ),
    }
    rng = np.random.default_rng(0)
    excess, deficit, checked = [], [], []
    wrong_excess = dict.fromkeys(wrong, -np.inf)
    for _ in range(SCENES):
        circles = scene(rng)
        scan = real_scan(circles)
        truth = cast(np.zeros(2), bearings, circles)
        bound = np.where(truth < near, truth, np.maximum(truth, far)).clip(lidar.min_range, lidar.max_range)
        seen = sensor_sees(truth, circles, lidar)
        adapted = adapter(scan)
        check = adapter.covered & seen
        checked.append(int(check.sum()))
        excess.append(float((adapted - bound)[check].max()))
        least = np.minimum(sector_minimum(bearings, half, circles), near)
        least = least.clip(lidar.min_range, lidar.max_range)
        deficit.append(float((least - adapted)[adapter.covered].max()))
        for name, other in wrong.items():
            out = other(scan)
            worst = float((out - bound)[other.covered & seen].max())
            wrong_excess[name] = max(wrong_excess[name], worst)
    print(
        f"worst excess {max(excess):.4f} m (tolerance {TOLERANCE:.4f} m), worst deficit {max(deficit):.1e} m"
    )
    assert min(checked) > 50  # of the 75 model rays in the field of view
    assert max(excess) <= TOLERANCE
    assert max(deficit) <= 1e-9  # each real point lies on an obstacle, in its sector
    for name, worst in wrong_excess.items():
        assert worst > 10 * TOLERANCE, f"the {name} layout kept to the bound (worst excess {worst} m)"


def far_bearings(layout: ScanLayout) -> np.ndarray:
    """(count,) the bearing from the centre of each real ray's point at range_max."""
    x, y, yaw = layout.offset
    angles = layout.angles() + yaw
    return np.arctan2(y + layout.range_max * np.sin(angles), x + layout.range_max * np.cos(angles))


@pytest.mark.parametrize("outside", OUTSIDE)
def test_outside_the_field_of_view(outside: str) -> None:
    """The rays behind a 270-degree LiDAR read max_range (default) or min_range; ``covered`` is the
    field of view, and the rays in it read the same either way."""
    lidar = LidarSpec()
    bearings, half = lidar.bearings(), np.pi / lidar.num_rays
    ends = far_bearings(LAYOUT)[[0, -1]]
    lo, hi = ends.min(), ends.max()  # the field of view seen from the centre, about (-130, 140) deg
    scan = real_scan(scene(np.random.default_rng(1)))
    default, adapter = ScanAdapter(LAYOUT, lidar), ScanAdapter(LAYOUT, lidar, outside=outside)
    assert adapter.outside == outside and default.outside == "max_range"
    free = adapter.covered.copy()  # before a call: what a scan of free space covers
    adapted = adapter(scan)
    expected = default(scan)
    covered = adapter.covered
    np.testing.assert_array_equal(covered, default.covered)
    np.testing.assert_array_equal(adapted[covered], expected[covered])
    assert np.all(covered[(bearings > lo + half) & (bearings < hi - half)])
    assert not np.any(covered[(bearings < lo - half) | (bearings > hi + half)])
    assert 74 <= covered.sum() <= 76 and adapter.unseen == lidar.num_rays - covered.sum()
    fill = lidar.max_range if outside == "max_range" else lidar.min_range
    np.testing.assert_array_equal(adapted[~covered], fill)
    assert np.abs(bearings[~covered]).min() > 0.7 * np.pi  # the unseen rays are behind
    adapter(np.full(COUNT, np.inf))
    np.testing.assert_array_equal(adapter.covered, free)


def test_sparse_lidar_leaves_rays_between_uncovered() -> None:
    """A LiDAR with coarser spacing than the model's covers only the model rays its rays fall in."""
    lidar = LidarSpec()
    layout = ScanLayout(-np.pi, 2 * np.pi / 40, 40, 0.1, 8.0)
    adapter = ScanAdapter(layout, lidar)
    adapted = adapter(np.full(40, 3.0))
    assert adapter.covered.sum() == 40 and adapter.unseen == 60
    np.testing.assert_array_equal(adapted[adapter.covered], 3.0)
    np.testing.assert_array_equal(adapted[~adapter.covered], lidar.max_range)


def test_no_return_and_faults() -> None:
    """inf and readings over range_max read the point at range_max (|offset + range_max u|, capped
    by the model's max_range); NaN and readings under range_min read min_range and are counted."""
    lidar = LidarSpec()
    adapter = ScanAdapter(LAYOUT, lidar)
    free = adapter(np.full(COUNT, np.inf))
    covered, reach = adapter.covered, np.hypot(*SENSOR)
    assert adapter.faults == 0
    assert np.all(free[covered] >= LAYOUT.range_max - reach)
    assert np.all(free[covered] <= LAYOUT.range_max + reach)
    np.testing.assert_array_equal(adapter(np.full(COUNT, 9.5)), free)
    np.testing.assert_array_equal(adapter(np.linspace(8.01, 1e6, COUNT)), free)
    exact = ScanAdapter(ScanLayout(-0.75 * np.pi, INCREMENT, COUNT, 0.1, 8.0), lidar)
    np.testing.assert_array_equal(exact(np.full(COUNT, np.inf))[exact.covered], LAYOUT.range_max)
    short = LidarSpec(max_range=5.0)
    np.testing.assert_array_equal(ScanAdapter(LAYOUT, short)(np.full(COUNT, np.inf)), short.max_range)

    scan = np.full(COUNT, 4.0)
    bad = np.array([10, 100, 200, 300])
    scan[bad] = [np.nan, 0.05, -1.0, -np.inf]
    adapted = adapter(scan)
    assert adapter.faults == len(bad)
    # the model rays the faulty real rays look along: the sectors of their points at range_max
    step = 2 * np.pi / lidar.num_rays
    rays = np.round((far_bearings(LAYOUT)[bad] + np.pi) / step).astype(int) % lidar.num_rays
    np.testing.assert_array_equal(adapted[rays], lidar.min_range)
    others = np.setdiff1d(np.flatnonzero(adapter.covered), rays)
    assert np.all(adapted[others] > 4.0 - reach) and np.all(adapted[others] < 4.0 + reach)
    adapter(np.full(COUNT, 4.0))
    assert adapter.faults == 0


@pytest.mark.parametrize(
    ("mounting", "yaw"), [((0.0, 0.0), 0.0), ((0.1, -0.05), 0.3)], ids=["centre", "mounted"]
)
def test_contract_layout_is_the_identity(mounting: tuple[float, float], yaw: float) -> None:
    """A layout of the contract's own rays, where its sensor sits, maps a scan to itself (clipped:
    over max_range is no return, under min_range and NaN a fault, both as the runtime reads them)."""
    lidar = LidarSpec(mounting_offset=mounting)
    n = lidar.num_rays
    layout = ScanLayout(-np.pi - yaw, 2 * np.pi / n, n, lidar.min_range, lidar.max_range, (*mounting, yaw))
    adapter = ScanAdapter(layout, lidar)
    scan = np.random.default_rng(2).uniform(0.0, 12.0, n)
    scan[[3, 7]] = [np.nan, np.inf]
    adapted = adapter(scan)
    assert adapted.dtype == np.float64 and adapted.shape == (n,)
    assert adapter.unseen == 0 and adapter.faults == int(np.count_nonzero(scan < lidar.min_range)) + 1
    expected = np.clip(np.nan_to_num(scan, nan=lidar.min_range), lidar.min_range, lidar.max_range)
    np.testing.assert_allclose(adapted, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("offset", [OFFSET, (0.0, 0.0, 0.0)], ids=["mounted", "centre"])
def test_clockwise_rays_match_counter_clockwise(offset: tuple[float, float, float]) -> None:
    """The same rays listed clockwise (negative angle_increment) give the same model scan."""
    lidar = LidarSpec()
    ccw = ScanLayout(-0.75 * np.pi, INCREMENT, COUNT, 0.1, 8.0, offset)
    cw = ScanLayout(ccw.angles()[-1], -INCREMENT, COUNT, 0.1, 8.0, offset)
    np.testing.assert_allclose(cw.angles()[::-1], ccw.angles(), rtol=0, atol=1e-12)
    scan = real_scan(scene(np.random.default_rng(3)))
    scan[[5, 50]] = np.nan
    forward, backward = ScanAdapter(ccw, lidar), ScanAdapter(cw, lidar)
    np.testing.assert_allclose(backward(scan[::-1]), forward(scan), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(backward.covered, forward.covered)
    assert backward.faults == forward.faults == 2


GOOD = {"angle_min": -1.0, "angle_increment": 0.01, "count": 200, "range_min": 0.1, "range_max": 8.0}


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"count": 0}, "count"),
        ({"count": 2.5}, "count"),
        ({"count": True}, "count"),
        ({"angle_increment": 0.0}, "angle_increment"),
        ({"range_min": 8.0}, "range_min < range_max"),
        ({"range_min": 9.0}, "range_min < range_max"),
        ({"range_min": -0.1}, "0 <= range_min"),
        ({"angle_min": float("nan")}, "angle_min"),
        ({"angle_increment": float("inf")}, "angle_increment"),
        ({"range_max": float("inf")}, "range_max"),
        ({"offset": (0.1, 0.0)}, "offset"),
        ({"offset": (0.1, float("nan"), 0.0)}, "offset"),
    ],
)
def test_bad_layouts_raise(change: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        ScanLayout(**{**GOOD, **change})


def test_bad_use_raises() -> None:
    layout = ScanLayout(**GOOD)
    with pytest.raises(
        ValueError, match=r"outside 'unknown' not found; available: \('max_range', 'min_range'\)"
    ):
        ScanAdapter(layout, LidarSpec(), outside="unknown")
    with pytest.raises(ValueError, match=r"shape \(200,\).*got \(100,\)"):
        ScanAdapter(layout, LidarSpec())(np.ones(100))
