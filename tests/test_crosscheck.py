"""sim.apps.crosscheck: its grid interpolation, its Theorem 1 order statistic, its draws, and a run."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from data.geometry import to_origin_frame
from ocr_vn.utils import wilson_interval as wilson
from sim.apps.crosscheck import (
    ValueGrid,
    clearance,
    draw_origins,
    environment_bootstrap,
    order_statistic,
    outlier_count,
    relative_states,
)

REPO = Path(__file__).resolve().parents[1]
LO, HI = np.array([-5.0, -5.0, -np.pi]), np.array([5.0, 5.0, np.pi])


@pytest.fixture
def grid() -> tuple[np.ndarray, ValueGrid]:
    value = np.random.default_rng(0).normal(size=(6, 7, 8)).astype(np.float32)
    return value, ValueGrid(value, LO, HI)


def test_the_interpolation_returns_the_grid_values_at_its_nodes(grid) -> None:
    value, interpolate = grid
    i, j, t = np.meshgrid(*(np.arange(n) for n in value.shape), indexing="ij")
    nodes = np.column_stack(
        [
            (-5 + 10 * i / 5).ravel(),
            (-5 + 10 * j / 6).ravel(),
            (-np.pi + 2 * np.pi * t / 8).ravel(),  # theta excludes +pi: node t is at -pi + t 2 pi / 8
        ]
    )
    np.testing.assert_allclose(interpolate(nodes), value.ravel(), atol=1e-6)


def test_the_interpolation_is_periodic_in_theta_and_joins_the_last_slice_to_the_first(grid) -> None:
    value, interpolate = grid
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    for turns in (-2, 1, 3):
        shifted = states + [0.0, 0.0, 2 * np.pi * turns]
        np.testing.assert_allclose(interpolate(shifted), interpolate(states), atol=1e-9)
    # between the last theta node (pi - 2 pi / 8) and pi = -pi: the mean of the last and first slices
    x, y = -5 + 10 * 2 / 5, -5 + 10 * 3 / 6
    between = interpolate(np.array([[x, y, np.pi - np.pi / 8]]))[0]
    assert between == pytest.approx(0.5 * (value[2, 3, -1] + value[2, 3, 0]), abs=1e-6)


def test_states_off_the_grid_in_px_or_py_are_refused(grid) -> None:
    _, interpolate = grid
    with pytest.raises(ValueError):
        interpolate(np.array([[5.2, 0.0, 0.0]]))


def brute_force_outliers(n: int, eps: Fraction, beta: Fraction) -> int | None:
    """The largest k whose exact binomial CDF is at most beta (rational arithmetic)."""
    cdf, found = Fraction(0), None
    for k in range(n + 1):
        cdf += math.comb(n, k) * eps**k * (1 - eps) ** (n - k)
        if cdf > beta:
            return found
        found = k
    return found


@pytest.mark.parametrize(
    ("n", "eps", "beta"), [(300, "1/10", "1/1000"), (700, "1/50", "1/100000"), (120, "1/5", "1/10")]
)
def test_the_outlier_count_equals_an_exact_count_of_the_binomial_tail(n: int, eps: str, beta: str) -> None:
    expected = brute_force_outliers(n, Fraction(eps), Fraction(beta))
    assert outlier_count(n, float(Fraction(eps)), float(Fraction(beta))) == expected


def test_the_outlier_count_matches_spec_and_says_when_n_is_too_small() -> None:
    assert outlier_count(100_000, 0.1, 1e-12) == 9338  # docs/calibration.md
    assert outlier_count(100_000, 0.01, 1e-12) == 786
    assert outlier_count(27_000, 0.001, 1e-12) is None  # (1 - 0.001)^27000 > 1e-12


def test_the_order_statistic_is_the_smallest_sample_that_at_most_k_samples_exceed() -> None:
    rng = np.random.default_rng(2)
    samples = rng.integers(0, 40, 200).astype(float)  # many ties
    for k in (0, 1, 7, 50, 199):
        delta = order_statistic(samples, k)
        brute = min(s for s in samples if np.count_nonzero(samples > s) <= k)
        assert delta == brute
        assert np.count_nonzero(samples >= delta) >= k + 1


def test_the_wilson_interval_holds_the_rate_and_matches_a_known_value() -> None:
    lo, hi = wilson(10, 100)
    assert lo < 0.1 < hi
    assert (lo, hi) == pytest.approx((0.05523, 0.17437), abs=1e-4)  # the textbook 95 % interval
    assert wilson(0, 50)[0] == 0.0 and wilson(0, 50)[1] > 0


def test_relative_states_agree_with_the_training_pairs_frame_change() -> None:
    rng = np.random.default_rng(3)
    states = np.column_stack([rng.uniform(-4, 4, (100, 2)), rng.uniform(-np.pi, np.pi, 100)])
    origins = np.column_stack([rng.uniform(-4, 4, (100, 2)), rng.uniform(-np.pi, np.pi, 100)])
    np.testing.assert_allclose(relative_states(states, origins), to_origin_frame(states, origins), atol=1e-12)


def test_origins_are_free_in_the_square_and_area_uniform_in_their_region() -> None:
    rng = np.random.default_rng(4)
    # two circles whose 1 m bands neither overlap nor leave the 4 m square
    obstacles = np.array([[-2.0, -2.0, 0.5], [2.0, 2.0, 0.3]])
    inner = obstacles[:, 2] + 0.3  # the robot's radius included
    band_areas = np.pi * ((inner + 1.0) ** 2 - inner**2)
    near, fallbacks = draw_origins(rng, obstacles, 4000, 1.0, 1.0, 4.0, 0.3)
    gap = clearance(near[:, :2], obstacles, 0.3)
    assert fallbacks == 0 and np.all((gap > 0) & (gap < 1.0)) and np.all(np.abs(near[:, :2]) < 4.0)
    # area-uniform: each band gets its share of the area (0.54), not one obstacle in two (0.5)
    first = np.hypot(*(near[:, :2] - obstacles[0, :2]).T) < inner[0] + 1.0
    assert np.mean(first) == pytest.approx(band_areas[0] / band_areas.sum(), abs=0.02)
    free, _ = draw_origins(rng, obstacles, 4000, 0.0, 1.0, 4.0, 0.3)
    gap = clearance(free[:, :2], obstacles, 0.3)
    assert np.all(gap > 0) and np.all((free[:, 2] >= -np.pi) & (free[:, 2] < np.pi))
    free_area = 64 - np.pi * np.sum(inner**2)
    assert np.mean(gap < 1.0) == pytest.approx(band_areas.sum() / free_area, abs=0.03)


def test_a_run_on_the_smoke_model_prints_and_writes_the_table(exported_smoke: Path, tmp_path: Path) -> None:
    out = tmp_path / "crosscheck"
    result = subprocess.run(
        [
            sys.executable, "-m", "sim.apps.crosscheck", f"paths.artifacts={exported_smoke}",
            f"output_dir={out}", f"hydra.run.dir={tmp_path}/outputs", "num_points=1500", "seeds=[0,1]",
            "scan_origins=5",
        ],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert "| split | origins | seed | N |" in result.stdout
    table = json.loads((out / "crosscheck.json").read_text())
    rows = table["rows"]
    assert [(r["split"], r["origins"], r["seed"]) for r in rows] == [
        (split, mode, seed)
        for split in ("calib", "test")
        for mode in ("uniform", "near_mix")
        for seed in (0, 1)
    ]
    assert all(r["n"] == 1500 and 0 < r["unsafe"] < 1500 for r in rows)
    assert table["scan_max_abs_difference"] < 1e-6  # MuJoCo's ray cast against the exact renderer
    assert (out / "crosscheck.md").read_text().count("| calib |") == 4


def test_the_environment_bootstrap_widens_where_events_cluster_in_one_environment() -> None:
    environments = np.arange(50)
    labels = np.repeat(environments, 100)
    members = np.ones(len(labels), dtype=bool)
    spread = np.zeros(len(labels), dtype=bool)
    spread[::100] = True  # one event in every environment: every resample has the same rate
    assert environment_bootstrap(spread, members, labels, environments, 500) == pytest.approx((0.01, 0.01))
    clustered = labels == 0  # the same 50 events, all in one environment
    lo, hi = environment_bootstrap(clustered, members, labels, environments, 500)
    wilson_lo, wilson_hi = wilson(50, 5000)
    assert lo == 0.0 < wilson_lo and hi > 2 * wilson_hi  # absent from ~37 % of resamples
