"""The oracle: its exact grids (solved once per problem, cached on disk), its lattice, its frame."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from data.store import CorruptFileError
from ocr_vn.runtime import DisturbanceEstimator
from ocr_vn.spec import ControlBox, DeploymentSpec
from sim.episode import run_episode
from sim.filters.grids import OracleGrids
from sim.filters.oracle import ExactValue, lattice, lattice_bound
from sim.types import EpisodeSpec

PILLAR = np.array([[0.0, 0.0, 0.8]])


def test_the_lattice_bound_is_the_least_lattice_point_at_or_above_the_estimate() -> None:
    axes = lattice(np.array([0.0, 0.0]), np.array([1.0, 2.0]))
    np.testing.assert_array_equal(axes[0], [0.0, 0.5, 1.0])
    rng = np.random.default_rng(0)
    estimates = np.vstack([rng.uniform([0, 0], [1, 2], (500, 2)), [[0.5, 1.0], [0.0, 0.0], [1.0, 2.0]]])
    for estimate in estimates:
        chosen = lattice_bound(estimate, axes)
        for value, pick, axis in zip(estimate, chosen, axes, strict=True):
            assert pick >= value and pick in axis
            assert not np.any((axis >= value) & (axis < pick))  # no smaller lattice point would do
    np.testing.assert_array_equal(lattice_bound(np.array([0.5, 1.0]), axes), [0.5, 1.0])  # exact hits stay
    # the lattice as lists (what the oracle's estimator passes) rounds alike; beyond the top and a
    # NaN get the top, below the bottom the bottom
    as_lists = tuple(axis.tolist() for axis in axes)
    for estimate in [*estimates, [1.5, -0.1], [np.nan, 0.3]]:
        assert (
            lattice_bound(np.array(estimate), as_lists).tolist()
            == lattice_bound(np.array(estimate), axes).tolist()
        )
    np.testing.assert_array_equal(lattice_bound(np.array([np.nan, -0.1]), as_lists), [1.0, 0.0])


def test_the_oracle_never_uses_a_bound_below_the_estimators() -> None:
    # a slippery, heavy robot: the estimates move through the lattice
    spec = EpisodeSpec(PILLAR, payload=1.0, friction=0.5, planner="NVE", filter="oracle", timeout=8.0)
    result = run_episode(spec)
    estimator = DisturbanceEstimator(spec.control_period, (0.0, 0.0), (1.0, 2.0))  # DeploymentSpec()'s range
    used = result.bounds
    assert len(used) == len(result.poses) and len({tuple(b) for b in used}) >= 2
    for t, pose in enumerate(result.poses):  # no pose noise: the estimate is fed the true poses
        estimate = estimator.update(pose, result.applied[t - 1] if t else None)
        assert np.all(used[t] >= estimate.bound - 1e-12), (t, used[t], estimate.bound)
        assert np.all(np.isin(used[t], lattice(estimator.bound_lo, estimator.bound_hi)))
        assert result.records[t].bound_clipped == estimate.clipped


def test_the_grid_of_a_scene_is_solved_once_for_every_episode(tmp_path: Path) -> None:
    grids = OracleGrids(tmp_path)
    first = run_episode(EpisodeSpec(PILLAR, planner="NVE", filter="oracle_fixed", timeout=3.0), grids=grids)
    run_episode(EpisodeSpec(PILLAR, planner="HMN", filter="oracle_fixed", timeout=3.0), grids=grids)
    assert (grids.solves, grids.loads) == (1, 0)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    # another process (a benchmark worker, a resumed run) reads it back instead of solving
    again = OracleGrids(tmp_path)
    second = run_episode(EpisodeSpec(PILLAR, planner="NVE", filter="oracle_fixed", timeout=3.0), grids=again)
    assert (again.solves, again.loads) == (0, 1)
    np.testing.assert_array_equal(first.poses, second.poses)
    # another bound of the scene is another grid, solved once however often it is asked for
    fixed = grids.field(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.3)
    calm = grids.field(PILLAR, np.zeros(2), ControlBox(), 0.3)
    assert grids.solves == 2 and (calm[..., 0] > fixed[..., 0]).any()
    assert grids.field(PILLAR, np.zeros(2), ControlBox(), 0.3) is calm and grids.solves == 2
    # a different problem is a different key
    key = grids.key(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.3)
    assert key != grids.key(PILLAR + 1e-9, np.array([0.3, 0.5]), ControlBox(), 0.3)
    assert key != grids.key(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.31)
    # a grid solved bit for bit as the store solves (the oracle's before its fused solve) is another
    assert key != OracleGrids(tmp_path, fused=False).key(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.3)


def test_a_damaged_grid_file_is_refused_with_its_name(tmp_path: Path) -> None:
    grids = OracleGrids(tmp_path)
    grids.field(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.3)
    path = next(tmp_path.glob("*.npz"))
    with np.load(path) as data:
        arrays = dict(data)
    arrays["value"] = arrays["value"] + np.float32(0.01)
    np.savez(path, **arrays)
    with pytest.raises(CorruptFileError, match=f"{path.name}: value checksum mismatch; delete it"):
        OracleGrids(tmp_path).field(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.3)
    path.write_bytes(b"not a zip")
    with pytest.raises(CorruptFileError, match="cannot be read"):
        OracleGrids(tmp_path).field(PILLAR, np.array([0.3, 0.5]), ControlBox(), 0.3)


def test_the_exact_value_gradient_is_in_the_frame_of_the_relative_state() -> None:
    exact = ExactValue(PILLAR, DeploymentSpec(), OracleGrids())
    bound = np.array([0.5, 1.0])
    true_pose = np.array([-1.7, 0.6, 0.4])
    frame = np.array([-2.1, 0.2, 1.1])  # where the scan was taken (x_r is relative to it)
    c, s = math.cos(frame[2]), math.sin(frame[2])

    def relative(world: np.ndarray) -> np.ndarray:
        dx, dy = world[:2] - frame[:2]
        return np.array([c * dx + s * dy, -s * dx + c * dy, world[2] - frame[2]])

    def world(x_r: np.ndarray) -> np.ndarray:
        return np.array(
            [frame[0] + c * x_r[0] - s * x_r[1], frame[1] + s * x_r[0] + c * x_r[1], frame[2] + x_r[2]]
        )

    x_r = relative(true_pose)
    exact.locate(true_pose, x_r)
    value, grad = exact(x_r, bound, np.zeros(100))
    assert value == pytest.approx(exact(x_r, bound, np.zeros(100))[0])
    step = 0.02
    for axis in range(3):  # central differences of V(world(x_r)) along each axis of x_r
        e = np.zeros(3)
        e[axis] = step
        values = []
        for shifted in (x_r + e, x_r - e):
            exact.locate(world(shifted), shifted)
            values.append(exact(shifted, bound, np.zeros(100))[0])
        assert grad[axis] == pytest.approx((values[0] - values[1]) / (2 * step), abs=0.05)
    exact.locate(np.array([9.0, 0.0, 0.0]), np.zeros(3))  # outside the grid: the filter passes
    assert exact(np.zeros(3), bound, np.zeros(100))[0] == math.inf
