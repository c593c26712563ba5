"""Theorem 1 (eq. 11) and the calibration stage (docs/calibration.md)."""

from __future__ import annotations

import json
import math
import shutil
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from scipy.special import gammaln, ndtr

from calibration.__main__ import calibrate
from calibration.breakdown import boundary_breakdown
from calibration.conformal import calibration_level, outlier_count, smallest_sample_size
from calibration.scoring import Scores, independent_counts, predict, score
from calibration.statistics import (
    Level,
    bootstrap_levels,
    held_out_check,
    levels,
    members,
    percentile_interval,
    statistic,
    violated,
)
from data.failure import signed_distance
from data.geometry import from_origin_frame, render_scan
from data.pairs import SamplingSpec
from data.store import GridStore
from ocr_vn.checkpoint import load_network
from ocr_vn.utils import file_sha256


def exact_outlier_count(n: int, eps: float, beta: float) -> int | None:
    """k by exact rational summation of the binomial CDF; None when no k qualifies."""
    p, bound = Fraction(eps), Fraction(beta)
    total, best = Fraction(0), None
    for i in range(n + 1):
        total += math.comb(n, i) * p**i * (1 - p) ** (n - i)
        if total > bound:
            return best
        best = i
    return best


@pytest.mark.parametrize("n", [50, 400, 1500])
@pytest.mark.parametrize("eps", [0.1, 0.05, 0.01])
@pytest.mark.parametrize("beta", [1e-2, 1e-6])
def test_outlier_count_matches_exact_arithmetic(n: int, eps: float, beta: float) -> None:
    expected = exact_outlier_count(n, eps, beta)
    if expected is None:
        with pytest.raises(ValueError, match="too few"):
            outlier_count(n, eps, beta)
    else:
        assert outlier_count(n, eps, beta) == expected


def test_outlier_counts_of_the_spec() -> None:
    assert outlier_count(100_000, 0.1, 1e-12) == 9338
    assert outlier_count(100_000, 0.01, 1e-12) == 786


def test_outlier_count_at_a_billion_points() -> None:
    n, eps, beta = 10**9, 1e-3, 1e-12
    k = outlier_count(n, eps, beta)

    def log_cdf(k: int) -> float:  # the terms below k fall geometrically: a window holds the sum
        i = np.arange(max(0, k - 60_000), k + 1, dtype=np.float64)
        terms = (
            gammaln(n + 1) - gammaln(i + 1) - gammaln(n - i + 1) + i * np.log(eps) + (n - i) * np.log1p(-eps)
        )
        return float(np.logaddexp.reduce(terms))

    assert log_cdf(k) <= math.log(beta) < log_cdf(k + 1)
    assert 0.99 * n * eps < k < n * eps


def test_too_few_points_names_the_smallest_sufficient_n() -> None:
    assert smallest_sample_size(0.01, 1e-12) == 2750
    assert 0.99**2750 <= 1e-12 < 0.99**2749
    with pytest.raises(ValueError, match="use at least N = 2750"):
        outlier_count(2749, 0.01, 1e-12)
    assert outlier_count(2750, 0.01, 1e-12) == 0


@pytest.mark.parametrize(
    ("eps", "beta", "n"), [(0.0, 0.1, 10), (1.0, 0.1, 10), (0.1, 1.5, 10), (0.1, 0.1, 0)]
)
def test_bad_arguments_are_refused(eps: float, beta: float, n: int) -> None:
    with pytest.raises(ValueError, match="must"):
        outlier_count(n, eps, beta)


def test_delta_is_the_right_order_statistic_with_ties() -> None:
    scores = np.array([2.0, 3.0, 1.0, 2.0, 2.0])
    assert [calibration_level(scores, k) for k in range(5)] == [3.0, 2.0, 2.0, 2.0, 1.0]
    with pytest.raises(ValueError, match="outlier count"):
        calibration_level(scores, 5)


def test_violation_rate_exceeds_eps_rarely() -> None:
    # standard normal scores: the true violation rate of delta is 1 - Phi(delta)
    rng = np.random.default_rng(0)
    n, eps, beta, trials = 2000, 0.05, 0.05, 2000
    k = outlier_count(n, eps, beta)
    deltas = np.array([calibration_level(rng.standard_normal(n), k) for _ in range(trials)])
    exceed = np.mean(1 - ndtr(deltas) > eps)
    assert exceed <= beta + 3 * math.sqrt(beta * (1 - beta) / trials)
    # and the bound is not vacuous: the naive (1 - eps) quantile exceeds eps about half the time
    naive = np.array([np.quantile(rng.standard_normal(n), 1 - eps) for _ in range(500)])
    assert np.mean(1 - ndtr(naive) > eps) > 0.3


def test_outlier_counts_by_hand() -> None:
    # N = 30, eps = 0.1, beta = 0.05: P(X <= 0) = 0.9^30 = 0.0424 <= beta, P(X <= 1) = 0.184 > beta
    assert outlier_count(30, 0.1, 0.05) == 0
    # N = 50: P(X <= 1) = 0.0052 + 0.0286 = 0.0338 <= beta, P(X <= 2) = 0.0338 + 0.0779 > beta
    assert outlier_count(50, 0.1, 0.05) == 1
    # N = 28: 0.9^28 = 0.0523 > beta, and 0.9^29 = 0.0471
    assert smallest_sample_size(0.1, 0.05) == 29
    with pytest.raises(ValueError, match="N = 28 calibration points are too few.*use at least N = 29"):
        outlier_count(28, 0.1, 0.05)


PREDICTED = np.array([1.0, 0.5, 3.0, -1.0, 0.3, 0.2])
TRUE = np.array([0.5, 1.0, 2.0, -2.0, 0.0, 0.1])  # one point exactly on the boundary V = 0


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("paper", [0.5, -0.5, 1.0, 1.0, 0.3, 0.1]),  # V_psi - V, over-estimates positive
        ("clipped", [0.5, -0.5, 0.0, 1.0, 0.3, 0.1]),  # min(., 1): 3 vs 2 above c counts as 0
        ("joint", [-np.inf, -np.inf, -np.inf, -1.0, 0.3, -np.inf]),  # V_psi where V <= 0 (0 included)
        ("conditional", [-1.0, 0.3]),  # the unsafe points alone
    ],
)
def test_each_statistic_on_hand_made_points(name: str, expected: list[float]) -> None:
    np.testing.assert_allclose(statistic(name, PREDICTED, TRUE, clip=1.0), expected)
    unsafe = [False, False, False, True, True, False]
    assert members(name, TRUE).tolist() == (unsafe if name == "conditional" else [True] * 6)


def test_the_clip_moves_with_c() -> None:
    np.testing.assert_allclose(statistic("clipped", [3.0, 0.2], [2.0, -0.4], clip=2.5), [0.5, 0.6])
    with pytest.raises(ValueError, match="'median' not found"):
        statistic("median", PREDICTED, TRUE)


def test_an_event_is_strictly_above_delta() -> None:
    # paper scores 0.5, -0.5, 1.0, 1.0, 0.3, 0.1: a score equal to delta is not a violation
    assert violated("paper", PREDICTED, TRUE, 0.5).tolist() == [False, False, True, True, False, False]
    # an unsafe point passes the filter's test when V_psi > delta
    assert violated("conditional", PREDICTED, TRUE, 0.3).tolist() == [False, False]
    assert violated("conditional", PREDICTED, TRUE, 0.29).tolist() == [False, True]
    assert violated("joint", PREDICTED, TRUE, -1.5).tolist() == [False, False, False, True, True, False]


def test_levels_with_ties_minus_infinity_and_too_few_points() -> None:
    # N = 50 at eps = 0.1, beta = 0.05: k = 1, so delta is the second largest sample
    tied = np.concatenate([np.arange(48.0), [70.0, 70.0]])
    (level,) = levels(tied, [0.1], 0.05)
    assert (level.num_points, level.k, level.delta) == (50, 1, 70.0)
    assert not violated("paper", tied, np.zeros(50), level.delta).any()  # the tie is not above delta
    distinct = np.concatenate([np.arange(48.0), [60.0, 70.0]])
    assert levels(distinct, [0.1], 0.05)[0].delta == 60.0
    # one unsafe point in 50: the joint statistic's second largest is minus infinity (any level)
    joint = statistic("joint", np.full(50, 2.0), np.r_[-1.0, np.ones(49)])
    assert levels(joint, [0.1], 0.05)[0].delta == -np.inf
    with pytest.raises(ValueError, match="use at least N = 29"):
        levels(np.zeros(28), [0.1], 0.05)


def test_the_bootstrap_resamples_whole_environments() -> None:
    # N = 4 at eps = 0.5, beta = 0.1 gives k = 0 (0.5^4 <= 0.1 < 5 * 0.5^4), so delta is the
    # largest sample; environment 7 holds 1 and 2, environment 3 holds 10 and 20
    assert outlier_count(4, 0.5, 0.1) == 0
    samples, labels = np.array([1.0, 10.0, 2.0, 20.0]), np.array([7, 3, 7, 3])
    deltas = bootstrap_levels(samples, labels, np.array([3, 7]), [0.5], 0.1, reps=4000, seed=1)[:, 0]
    assert set(deltas) == {2.0, 20.0}  # 7 drawn twice: 2; 3 drawn at least once: 20
    assert abs(np.mean(deltas == 2.0) - 0.25) < 0.03
    # an environment without samples still takes its share of the draws: with 3 environments, a
    # resample holds fewer than 4 samples (too few) unless 3 or 7 is drawn at least twice
    deltas = bootstrap_levels(samples, labels, np.array([3, 7, 9]), [0.5], 0.1, reps=4000, seed=1)[:, 0]
    assert abs(np.mean(np.isnan(deltas)) - 7 / 27) < 0.03
    with pytest.raises(ValueError, match="not among the environments"):
        bootstrap_levels(samples, labels, np.array([3, 8]), [0.5], 0.1, reps=10)


def test_percentile_interval_drops_failed_resamples_and_keeps_minus_infinity() -> None:
    values = np.r_[np.nan, -np.inf, np.arange(1.0, 100.0)]  # 100 values once the NaN is dropped
    assert percentile_interval(values, 0.9) == (4.0, 94.0)  # the 5th and the 95th smallest
    assert percentile_interval(np.r_[-np.inf, -np.inf, 1.0, 2.0], 0.5)[0] == -np.inf
    lo, hi = percentile_interval(np.array([np.nan]), 0.9)
    assert np.isnan(lo) and np.isnan(hi)


def test_the_held_out_check_counts_by_environment() -> None:
    # environment 0: one of two points violates (score 1 > 0.5); environment 1: none of two
    level = Level(eps=0.1, num_points=10, k=0, delta=0.5)
    predicted, true = np.array([1.5, 0.2, 0.1, 0.0]), np.array([0.5, 0.1, 0.3, 0.2])
    check = held_out_check("paper", predicted, true, np.array([0, 0, 1, 1]), np.array([0, 1]), level)
    assert (check.events, check.points, check.rate) == (1, 4, 0.25)
    assert (check.environments, check.environments_with_events) == (2, 1)
    assert check.interval == (0.0, 0.5)  # resamples {1, 1}, {0, 1} and {0, 0}
    # the conditional check counts the unsafe points only; an unsafe point passes when V_psi > delta
    unsafe = held_out_check(
        "conditional", np.array([0.6, 0.4, 2.0]), np.array([-0.1, 0.0, 1.0]), np.array([0, 1, 1]),
        np.array([0, 1, 2]), level,
    )  # fmt: skip
    assert (unsafe.events, unsafe.points, unsafe.environments_with_events) == (1, 2, 1)


def smoke_calibration(compose_config, artifacts: Path, out: Path, *overrides: str):
    return compose_config(
        "calibrate",
        ["experiment=smoke", f"paths.artifacts={artifacts}", f"calibration.output_dir={out}", *overrides],
    )


def test_calibration_stage_writes_every_output(compose_config, smoke_artifacts: Path, tmp_path: Path) -> None:
    summary = calibrate(smoke_calibration(compose_config, smoke_artifacts, tmp_path))
    for name in ("calibration.json", "report.md", "scores.png", "predicted_vs_true.png", "value_slices.png"):
        assert (tmp_path / name).stat().st_size > 0
    stored = json.loads((tmp_path / "calibration.json").read_text())
    assert stored == json.loads(json.dumps(summary))
    paper = stored["statistics"]["paper"]["levels"]
    assert [row["k"] for row in paper] == [outlier_count(5000, e, 1e-12) for e in (0.1, 0.01)]
    deltas = [row["delta"] for row in paper]
    assert deltas[0] <= deltas[1]  # a smaller violation rate needs a larger margin
    assert set(stored["statistics"]) == {"paper", "clipped", "joint", "conditional"}
    # the conditional statistic counts the unsafe points only
    unsafe = round(stored["unsafe_fraction"] * 5000)
    assert stored["statistics"]["conditional"]["num_points"] == unsafe
    deployed = stored["deployed"]
    conditional = stored["statistics"]["conditional"]["levels"][0]
    assert (deployed["score"], deployed["eps"], deployed["delta"]) == (
        "conditional",
        0.1,
        conditional["delta"],
    )
    assert deployed["num_points"] == unsafe and deployed["distribution"] == "uniform_free"
    assert deployed["num_environments"] == 3 and deployed["interval"] == conditional["interval"]
    lo, hi = paper[0]["interval"]
    assert lo <= hi and paper[0]["bootstrap_failed"] == 0
    # the check runs on the test split: 200 points in each of its 2 environments
    check = paper[0]["held_out"]
    assert (check["points"], check["environments"]) == (400, 2) and stored["test"]["num_points"] == 400
    assert check["lo"] <= check["rate"] <= check["hi"]
    assert stored["model_sha256"] == file_sha256(smoke_artifacts / "model" / "best.ckpt")
    assert "| paper | 0.1 |" in (tmp_path / "report.md").read_text()
    breakdown = stored["near_boundary_breakdown"]
    for key in ("by_disturbance", "by_deficit"):
        assert sum(row["points"] for row in breakdown[key]) == breakdown["points"] > 0
    assert breakdown["mae"] == pytest.approx(stored["near_boundary_mae"])
    assert "| l - V | points | mean abs error (m) | bias (m) |" in (tmp_path / "report.md").read_text()
    # the same settings draw the same points
    again = calibrate(smoke_calibration(compose_config, smoke_artifacts, tmp_path / "again"))
    assert again["statistics"] == summary["statistics"]


def test_another_score_and_distribution_are_deployed_with_their_description(
    compose_config, smoke_artifacts: Path, tmp_path: Path
) -> None:
    summary = calibrate(
        smoke_calibration(
            compose_config, smoke_artifacts, tmp_path, "calibration.score=clipped",
            "calibration.distribution=near_obstacles",
        )
    )  # fmt: skip
    deployed = summary["deployed"]
    assert (deployed["score"], deployed["distribution"]) == ("clipped", "near_obstacles")
    assert deployed["delta"] == summary["statistics"]["clipped"]["levels"][0]["delta"]
    # origins near obstacles see more unsafe states than origins anywhere in free space
    uniform = calibrate(smoke_calibration(compose_config, smoke_artifacts, tmp_path / "uniform"))
    assert summary["unsafe_fraction"] > uniform["unsafe_fraction"]


def hand_made_scores(predicted, true, dbar_xy, clearance) -> Scores:
    n = len(true)
    return Scores(
        predicted=np.asarray(predicted, dtype=np.float32), true=np.asarray(true, dtype=np.float32),
        environment=np.zeros(n, dtype=np.int64), origin=np.zeros((n, 3)), state=np.zeros((n, 3), np.float32),
        disturbance_bound=np.stack([dbar_xy, np.ones(n)], axis=1).astype(np.float32),
        clearance=np.asarray(clearance, dtype=np.float64),
    )  # fmt: skip


def test_the_boundary_breakdown_bins_by_bound_and_deficit() -> None:
    scores = hand_made_scores(
        predicted=[0.2, -0.2, 0.5, 0.45, 3.0, -2.0],
        true=[0.1, -0.1, 0.3, 0.4, 2.0, -1.0],  # the last two lie outside -0.3 < V < 0.5: not counted
        dbar_xy=[0.1, 0.1, 0.6, 0.9, 0.1, 0.1],
        clearance=[0.2, 0.0, 1.5, 0.45, 2.0, 0.0],
    )
    breakdown = boundary_breakdown(scores)
    assert breakdown["points"] == 4
    assert breakdown["mae"] == pytest.approx((0.1 + 0.1 + 0.2 + 0.05) / 4, abs=1e-6)
    by_bound = breakdown["by_disturbance"]
    assert [row["points"] for row in by_bound] == [2, 0, 1, 1]
    assert by_bound[0]["mae"] == pytest.approx(0.1, abs=1e-6)
    assert by_bound[0]["bias"] == pytest.approx(0.0, abs=1e-6)
    assert by_bound[1]["mae"] is None and by_bound[3]["hi"] is None
    by_deficit = breakdown["by_deficit"]  # deficits 0.1, 0.1, 1.2, 0.05
    assert [row["points"] for row in by_deficit] == [3, 0, 0, 1] and by_deficit[0]["lo"] is None
    assert by_deficit[3]["bias"] == pytest.approx(0.2, abs=1e-6)


def test_no_two_points_share_a_scan(smoke_artifacts: Path) -> None:
    trained = load_network(smoke_artifacts / "model" / "best.ckpt")
    store = GridStore.open(smoke_artifacts, "calib")
    sampling = SamplingSpec(rel_radius=0.1, lidar=trained.spec.lidar, origins_per_environment=10)
    counts = independent_counts(store, 3000, seed=0)
    assert sum(counts.values()) == 3000 and set(counts) == set(store.indices)
    assert counts == independent_counts(store, 3000, seed=0) != independent_counts(store, 3000, seed=1)
    scores = score(trained.net, store, sampling, counts, seed=0, chunk_points=1000, progress=False)
    assert len(scores) == 3000
    assert len(np.unique(scores.origin, axis=0)) == 3000  # every point has its own origin
    assert np.all(np.hypot(scores.state[:, 0], scores.state[:, 1]) <= 0.1 + 1e-6)
    for index, count in counts.items():
        assert np.sum(scores.environment == index) == count
    # and each was scored with the scan rendered at its own origin
    chosen = np.random.default_rng(0).choice(3000, size=40, replace=False)
    for i in chosen:
        environment = store.load(int(scores.environment[i]))
        scan = render_scan(scores.origin[i], environment.obstacles, trained.spec.lidar).astype(np.float32)
        dbar = environment.disturbance_bound.astype(np.float32)
        value = predict(trained.net, scores.state[i][None], dbar[None], scan[None])
        np.testing.assert_allclose(value, scores.predicted[i], atol=1e-5)
        # its bound is its environment's, its clearance l that of its own state in the world
        np.testing.assert_array_equal(scores.disturbance_bound[i], dbar)
        world = from_origin_frame(scores.state[i].astype(np.float64), scores.origin[i])
        expected = signed_distance(world[:2], environment.obstacles, store.spec.environments.robot_radius)
        np.testing.assert_allclose(scores.clearance[i], expected, atol=1e-6)
        assert scores.true[i] <= scores.clearance[i] + 0.05  # V <= l, up to the grid's interpolation
    again = score(trained.net, store, sampling, counts, seed=0, chunk_points=700, progress=False)
    # chunking changes nothing but the matmul's blocking: float32 rounding, never another point's value
    np.testing.assert_allclose(again.predicted, scores.predicted, rtol=0, atol=1e-6)


def test_the_calib_and_test_splits_draw_unrelated_points(smoke_artifacts: Path) -> None:
    # environment 0 of both splits with the same seed: with a shared random stream the origins
    # would coincide wherever both environments are free
    trained = load_network(smoke_artifacts / "model" / "best.ckpt")
    sampling = SamplingSpec(rel_radius=0.1, lidar=trained.spec.lidar)
    origins = [
        score(
            trained.net, GridStore.open(smoke_artifacts, split), sampling, {0: 50}, 0, progress=False
        ).origin
        for split in ("calib", "test")
    ]
    assert not np.isin(origins[0][:, 0], origins[1][:, 0]).any()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("calibration.test_points_per_environment=0", "test_points_per_environment must be an integer"),
        ("calibration.delta_coverage=1.5", r"delta_coverage must lie in \(0, 1\)"),
        ("calibration.num_points=1000", "use at least N = 2750"),
        ("calibration.num_points=0", "num_points must be an integer >= 1"),
        ("calibration.score=median", "calibration.score='median' not found"),
        ("calibration.distribution=grid", "calibration.distribution='grid' not found"),
        ("calibration.beta=0", r"must lie in \(0, 1\)"),
        ("calibration.eps=[0.1,1.5]", r"must lie in \(0, 1\)"),
        ("calibration.deployed_eps=0.05", "deployed_eps=0.05 must be one of"),
    ],
)
def test_bad_settings_fail_before_scoring(
    compose_config, smoke_artifacts: Path, tmp_path: Path, override, message
) -> None:
    with pytest.raises(ValueError, match=message):
        calibrate(smoke_calibration(compose_config, smoke_artifacts, tmp_path, override))
    assert not tmp_path.joinpath("calibration.json").exists()


def test_calibration_reads_only_the_calib_and_test_splits(
    compose_config, smoke_artifacts: Path, tmp_path: Path
) -> None:
    for split in ("calib", "test"):
        shutil.copytree(smoke_artifacts / "grids" / split, tmp_path / "grids" / split)
    cfg = smoke_calibration(
        compose_config, smoke_artifacts, tmp_path / "out", f"paths.grids={tmp_path / 'grids'}"
    )
    reference = calibrate(smoke_calibration(compose_config, smoke_artifacts, tmp_path / "reference"))
    assert calibrate(cfg)["statistics"] == reference["statistics"]
    shutil.rmtree(tmp_path / "grids" / "test")
    with pytest.raises(FileNotFoundError, match="grids/test"):
        calibrate(cfg)


def with_edited_manifest(compose_config, artifacts: Path, tmp_path: Path, split: str, key: tuple, value):
    """A smoke calibration of a copy of the smoke store whose ``split`` manifest has ``key`` = ``value``."""
    shutil.copytree(artifacts / "grids", tmp_path / "grids")
    path = tmp_path / "grids" / split / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest[key[0]][key[1]] = value
    path.write_text(json.dumps(manifest))
    return smoke_calibration(compose_config, artifacts, tmp_path / "out", f"paths.grids={tmp_path / 'grids'}")


def test_calib_and_test_splits_of_different_configurations_are_refused(
    compose_config, smoke_artifacts: Path, tmp_path: Path
) -> None:
    cfg = with_edited_manifest(
        compose_config, smoke_artifacts, tmp_path, "test", ("solver", "accuracy"), "very_high"
    )
    with pytest.raises(ValueError, match="calib and test splits.*solver.accuracy"):
        calibrate(cfg)


def test_model_and_data_with_different_input_specs_are_refused(
    compose_config, smoke_artifacts: Path, tmp_path: Path
) -> None:
    cfg = with_edited_manifest(
        compose_config, smoke_artifacts, tmp_path, "calib", ("environments", "dbar_xy"), [0.0, 0.5]
    )
    with pytest.raises(ValueError, match=r"disturbance_hi: \[1.0, 2.0\] != \[0.5, 2.0\]"):
        calibrate(cfg)
