"""The LiDAR renderer, the frame change and the visibility test (docs/data.md)."""

from __future__ import annotations

import numpy as np
import pytest

from data.geometry import (
    LidarSpec,
    from_origin_frame,
    gradient_to_origin_frame,
    render_scan,
    rotate,
    scan_range_at,
    to_origin_frame,
    visible,
    wrap_angle,
)

LIDAR = LidarSpec()


def sphere_trace(origin: np.ndarray, angle: float, obstacles: np.ndarray, lidar: LidarSpec) -> float:
    """Range along one ray by marching with the distance to the nearest circle (an independent method)."""
    direction = np.array([np.cos(angle), np.sin(angle)])
    t = 0.0
    for _ in range(200_000):
        point = origin + t * direction
        gap = np.min(np.hypot(*(point - obstacles[:, :2]).T) - obstacles[:, 2]) if len(obstacles) else np.inf
        if gap < 1e-9:
            break
        t += gap
        if t > lidar.max_range:
            return lidar.max_range
    return float(np.clip(t, lidar.min_range, lidar.max_range))


def reference_scan(pose: np.ndarray, obstacles: np.ndarray, lidar: LidarSpec) -> np.ndarray:
    sensor = lidar.sensor_positions(pose)
    return np.array([sphere_trace(sensor, pose[2] + b, obstacles, lidar) for b in lidar.bearings()])


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.15, -0.05)])
def test_renderer_matches_ray_marching(offset: tuple[float, float]) -> None:
    rng = np.random.default_rng(0)
    lidar = LidarSpec(mounting_offset=offset)
    for _ in range(5):
        obstacles = np.hstack([rng.uniform(-5, 5, (8, 2)), rng.uniform(0.1, 1.0, (8, 1))])
        pose = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)])
        scan = render_scan(pose, obstacles, lidar)
        assert scan.shape == (100,)
        np.testing.assert_allclose(scan, reference_scan(pose, obstacles, lidar), atol=1e-3)


def test_renderer_handles_tangent_inside_and_empty_cases() -> None:
    pose = np.array([0.0, 0.0, 0.0])
    # the ray at bearing 0 grazes the top of this circle at x = 3
    tangent = np.array([[3.0, 0.5, 0.5]])
    assert render_scan(pose, tangent, LIDAR)[50] == pytest.approx(3.0, abs=1e-6)
    assert render_scan(pose, tangent, LIDAR)[50] == pytest.approx(
        sphere_trace(pose[:2], 0.0, tangent, LIDAR), abs=1e-3
    )
    # a surface closer than the minimum range reads the minimum range, on every ray that hits it
    close = np.array([[0.3, 0.0, 0.2]])
    scan = render_scan(pose, close, LIDAR)
    assert scan[50] == pytest.approx(0.2)
    np.testing.assert_allclose(scan, reference_scan(pose, close, LIDAR), atol=1e-3)
    # a sensor inside an obstacle reads the minimum range everywhere
    np.testing.assert_array_equal(render_scan(pose, np.array([[0.1, 0.0, 1.0]]), LIDAR), 0.2)
    # no obstacles, or one behind the range: every ray reads the maximum range
    np.testing.assert_array_equal(render_scan(pose, np.zeros((0, 3)), LIDAR), 10.0)
    np.testing.assert_array_equal(render_scan(pose, np.array([[12.0, 0.0, 1.0]]), LIDAR), 10.0)


def test_renderer_bearings_follow_the_heading() -> None:
    obstacles = np.array([[0.0, 2.0, 0.5]])  # straight ahead of a robot facing +y
    scan = render_scan(np.array([0.0, 0.0, np.pi / 2]), obstacles, LIDAR)
    assert np.argmin(scan) == 50 and scan[50] == pytest.approx(1.5)
    batch = render_scan(np.zeros((4, 2, 3)), obstacles, LIDAR)
    assert batch.shape == (4, 2, 100)


def test_frame_change_round_trip_and_gradient() -> None:
    rng = np.random.default_rng(1)
    origins = np.column_stack([rng.uniform(-3, 3, (50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    states = np.column_stack([rng.uniform(-3, 3, (50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    relative = to_origin_frame(states, origins)
    back = from_origin_frame(relative, origins)
    np.testing.assert_allclose(back[:, :2], states[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - states[:, 2]), 0, atol=1e-12)

    def field(x: np.ndarray) -> np.ndarray:  # a smooth world-frame field
        return np.sin(x[..., 0]) * np.cos(0.5 * x[..., 1]) + 0.3 * np.sin(x[..., 2]) * x[..., 0]

    def world_gradient(x: np.ndarray) -> np.ndarray:
        return np.stack(
            [
                np.cos(x[..., 0]) * np.cos(0.5 * x[..., 1]) + 0.3 * np.sin(x[..., 2]),
                -0.5 * np.sin(x[..., 0]) * np.sin(0.5 * x[..., 1]),
                0.3 * np.cos(x[..., 2]) * x[..., 0],
            ],
            axis=-1,
        )

    expected = gradient_to_origin_frame(world_gradient(states), origins[:, 2])
    h = 1e-6
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        plus = field(from_origin_frame(relative + step, origins))
        minus = field(from_origin_frame(relative - step, origins))
        np.testing.assert_allclose((plus - minus) / (2 * h), expected[:, axis], atol=1e-6)


def test_rotate_is_a_rotation() -> None:
    np.testing.assert_allclose(rotate(np.array([1.0, 0.0]), np.pi / 2), [0.0, 1.0], atol=1e-15)


def test_scan_interpolation_is_periodic() -> None:
    scan = np.arange(100, dtype=float)[None]
    bearings = LIDAR.bearings()
    np.testing.assert_allclose(scan_range_at(scan, bearings[None], 100), scan)
    # halfway between the last ray (bearing pi - step) and the first (bearing -pi)
    halfway = np.pi - np.pi / 100
    assert scan_range_at(scan, np.array([[halfway]]), 100)[0, 0] == pytest.approx(49.5)


def test_visibility_excludes_shadows_and_keeps_open_space() -> None:
    pose = np.array([[0.0, 0.0, 0.0]])
    obstacles = np.array([[2.0, 0.0, 0.5]])
    scan = render_scan(pose, obstacles, LIDAR)
    points = np.array([[[3.0, 0.0], [2.6, 0.1], [1.0, 0.0], [0.0, 2.0], [-3.0, -1.0], [2.0, 0.0]]])
    np.testing.assert_array_equal(visible(pose, scan, points, obstacles, LIDAR), [[0, 0, 1, 1, 1, 0]])
    # a thin obstacle between two rays: the scan misses it, the line-of-sight test does not
    thin = np.array([[5.0, 5.0 * np.tan(np.pi / 100), 0.02]])
    thin_scan = render_scan(pose, thin, LIDAR)
    assert np.all(thin_scan == 10.0)
    behind = np.array([[[7.0, 7.0 * np.tan(np.pi / 100)]]])
    assert not visible(pose, thin_scan, behind, thin, LIDAR)[0, 0]
