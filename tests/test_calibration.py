"""Theorem 1 (eq. 11) and the calibration stage (SPEC section 7)."""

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
from calibration.conformal import calibration_level, outlier_count, smallest_sample_size
from ocr_vn.checkpoint import file_sha256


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
    assert (deployed["score"], deployed["eps"], deployed["delta"]) == ("paper", 0.1, deltas[0])
    assert deployed["num_points"] == 5000 and deployed["distribution"] == "uniform_free"
    assert paper[0]["held_out"]["points"] == stored["holdout_points"]
    assert stored["model_sha256"] == file_sha256(smoke_artifacts / "model" / "best.ckpt")
    assert "| paper | 0.1 |" in (tmp_path / "report.md").read_text()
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


@pytest.mark.parametrize(
    ("override", "message"),
    [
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


def test_model_and_data_with_different_input_specs_are_refused(
    compose_config, smoke_artifacts: Path, tmp_path: Path
) -> None:
    shutil.copytree(smoke_artifacts / "grids", tmp_path / "grids")
    manifest_path = tmp_path / "grids" / "val" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["environments"]["dbar_xy"] = [0.0, 0.5]
    manifest_path.write_text(json.dumps(manifest))
    cfg = smoke_calibration(
        compose_config, smoke_artifacts, tmp_path / "out", f"paths.grids={tmp_path / 'grids'}"
    )
    with pytest.raises(ValueError, match=r"disturbance_hi: \[1.0, 2.0\] != \[0.5, 2.0\]"):
        calibrate(cfg)
