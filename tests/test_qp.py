"""The exact QP of eq. 16 against quadprog (docs/export.md), with the paper's and a weighted objective."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from ocr_vn.runtime import solve_filter_qp, tie_break_nominal

LO, HI = np.array([0.0, -2.0]), np.array([2.0, 2.0])
SLACK = 1e3
PAPER = (1.0, 1.0)


def reference(
    omega_nom, grad, theta, dbar, lo=LO, hi=HI, slack_weight=SLACK, weights=PAPER
) -> tuple[np.ndarray, float]:
    """quadprog on x = (v, w, s): min x' G x / 2 - a' x  s.t.  C' x >= b."""
    a = np.array([grad[0] * np.cos(theta) + grad[1] * np.sin(theta), grad[2]])
    c = dbar[0] * np.hypot(grad[0], grad[1]) + dbar[1] * abs(grad[2])
    G = 2 * np.diag([weights[0], weights[1], slack_weight])
    linear = np.array([2 * weights[0] * omega_nom[0], 2 * weights[1] * omega_nom[1], 0.0])
    C = np.array([[a[0], a[1], 1.0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]).T
    b = np.array([c, lo[0], -hi[0], lo[1], -hi[1], 0.0])
    x = quadprog.solve_qp(G, linear, C, b)[0]
    return x[:2], x[2]


def objective(omega, slack, omega_nom, weights=PAPER) -> np.ndarray:
    return np.sum(np.array(weights) * (omega - omega_nom) ** 2, axis=-1) + SLACK * slack**2


def random_instances(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    omega_nom = np.column_stack([rng.uniform(-1, 3, n), rng.uniform(-3, 3, n)])
    grad = rng.normal(size=(n, 3)) * rng.choice([0.01, 1.0, 10.0], size=(n, 1))
    return omega_nom, grad, rng.uniform(-np.pi, np.pi, n), rng.uniform([0, 0], [1, 2], (n, 2))


def check_against_reference(omega, slack, omega_nom, grad, theta, dbar, weights=PAPER) -> None:
    a = np.stack([grad[:, 0] * np.cos(theta) + grad[:, 1] * np.sin(theta), grad[:, 2]], axis=-1)
    c = dbar[:, 0] * np.hypot(grad[:, 0], grad[:, 1]) + dbar[:, 1] * np.abs(grad[:, 2])
    assert np.all(omega >= LO - 1e-12) and np.all(omega <= HI + 1e-12) and np.all(slack >= 0)
    assert np.all(np.sum(a * omega, axis=1) + slack >= c - 1e-9 * (1 + np.abs(c)))
    expected = np.array(
        [
            objective(*reference(*args, weights=weights), args[0], weights)
            for args in zip(omega_nom, grad, theta, dbar, strict=True)
        ]
    )
    got = objective(omega, slack, omega_nom, weights)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


def test_batch_matches_quadprog_on_10000_instances() -> None:
    omega_nom, grad, theta, dbar = random_instances(10_000)
    omega, slack = solve_filter_qp(omega_nom, grad, theta, dbar, LO, HI, SLACK)
    check_against_reference(omega, slack, omega_nom, grad, theta, dbar)


@pytest.mark.parametrize("weights", [(10.0, 1.0), (1.0, 25.0), (0.3, 0.07)])
def test_weighted_batch_matches_quadprog_on_10000_instances(weights) -> None:
    omega_nom, grad, theta, dbar = random_instances(10_000, seed=4)
    omega, slack = solve_filter_qp(omega_nom, grad, theta, dbar, LO, HI, SLACK, weights=weights)
    check_against_reference(omega, slack, omega_nom, grad, theta, dbar, weights)


def test_unit_weights_are_the_paper_objective_bit_for_bit() -> None:
    omega_nom, grad, theta, dbar = random_instances(2000, seed=6)
    paper = solve_filter_qp(omega_nom, grad, theta, dbar, LO, HI)
    unit = solve_filter_qp(omega_nom, grad, theta, dbar, LO, HI, weights=(1.0, 1.0))
    np.testing.assert_array_equal(paper[0], unit[0])
    np.testing.assert_array_equal(paper[1], unit[1])


def test_heavier_v_weight_turns_before_it_brakes() -> None:
    # facing +x, the value falls driving forward and rises turning left: the paper objective
    # mostly brakes, a dear v mostly turns; both meet the same constraint
    args = (np.array([1.5, 0.0]), np.array([-1.0, 0.0, 0.5]), 0.0, np.array([0.0, 0.0]), LO, HI)
    paper, paper_slack = solve_filter_qp(*args)
    weighted, weighted_slack = solve_filter_qp(*args, weights=(10.0, 1.0))
    assert weighted[0] > paper[0] + 0.5 and weighted[1] > paper[1] + 0.5
    for omega, slack in ((paper, paper_slack), (weighted, weighted_slack)):
        assert -omega[0] + 0.5 * omega[1] + slack == pytest.approx(0.0, abs=1e-12)  # on the boundary


@pytest.mark.parametrize("weights", [PAPER, (10.0, 1.0)])
def test_single_robot_calls_match_quadprog(weights) -> None:
    """One robot's call (no batch axis, a scalar theta) gives a (2,) twist and a scalar slack."""
    omega_nom, grad, theta, dbar = random_instances(1000, seed=1)
    results = [
        solve_filter_qp(*args, LO, HI, SLACK, weights=weights)
        for args in zip(omega_nom, grad, theta, dbar, strict=True)
    ]
    assert all(r[0].shape == (2,) and np.shape(r[1]) == () for r in results)
    omega = np.array([r[0] for r in results])
    slack = np.array([float(r[1]) for r in results])
    check_against_reference(omega, slack, omega_nom, grad, theta, dbar, weights)


@pytest.mark.parametrize("batched", [False, True])
def test_edge_cases(batched: bool) -> None:
    def solve(omega_nom, grad, theta, dbar):
        if not batched:
            omega, slack = solve_filter_qp(
                np.array(omega_nom), np.array(grad), theta, np.array(dbar), LO, HI, SLACK
            )
            return omega, float(slack)
        omega, slack = solve_filter_qp(
            np.array([omega_nom]), np.array([grad]), np.array([theta]), np.array([dbar]), LO, HI, SLACK
        )
        return omega[0], float(slack[0])

    # inactive: the nominal already satisfies the constraint and is returned untouched
    omega, slack = solve([1.0, 0.5], [1.0, 0.0, 0.0], 0.0, [0.0, 0.0])
    np.testing.assert_allclose(omega, [1.0, 0.5])
    assert slack == 0
    # nominal outside the box with an inactive constraint: projected onto the box
    omega, slack = solve([3.0, -2.5], [1.0, 0.0, 0.0], 0.0, [0.0, 0.0])
    np.testing.assert_allclose(omega, [2.0, -2.0])
    assert slack == 0
    # zero gradient: nothing to protect, the (clipped) nominal passes
    omega, slack = solve([1.5, 2.5], [0.0, 0.0, 0.0], 1.0, [1.0, 2.0])
    np.testing.assert_allclose(omega, [1.5, 2.0])
    assert slack == 0
    # active: the value falls when driving forward (g1 < 0 facing +x), so the filter slows down
    omega, slack = solve([2.0, 0.0], [-1.0, 0.0, 0.0], 0.0, [0.2, 0.0])
    expected_omega, expected_slack = reference([2.0, 0.0], [-1.0, 0.0, 0.0], 0.0, [0.2, 0.0])
    np.testing.assert_allclose(omega, expected_omega, atol=1e-9)
    assert omega[0] == pytest.approx(0.0, abs=1e-3)
    # slack active: with a small gradient, part of the correction is cheaper in slack than in twist
    omega, slack = solve([1.0, 0.0], [0.1, 0.0, 0.1], 0.0, [1.0, 2.0])
    expected_omega, expected_slack = reference([1.0, 0.0], [0.1, 0.0, 0.1], 0.0, [1.0, 2.0])
    np.testing.assert_allclose(omega, expected_omega, atol=1e-7)
    assert slack == pytest.approx(expected_slack, rel=1e-6) and slack > 1e-3


def test_any_leading_batch_shape() -> None:
    omega_nom, grad, theta, dbar = random_instances(24, seed=3)
    omega, slack = solve_filter_qp(
        omega_nom.reshape(4, 6, 2), grad.reshape(4, 6, 3), theta.reshape(4, 6), dbar.reshape(4, 6, 2), LO, HI
    )
    assert omega.shape == (4, 6, 2) and slack.shape == (4, 6)
    flat_omega, _ = solve_filter_qp(omega_nom, grad, theta, dbar, LO, HI)
    np.testing.assert_allclose(omega.reshape(24, 2), flat_omega)


def test_tie_break_turns_to_the_given_side_only_when_head_on_and_violating() -> None:
    # facing +x with the obstacle straight ahead: grad points back (-x), dV/dtheta = 0
    head_on = np.array([-1.0, 0.0, 0.0])
    nominal = np.array([1.5, 0.1])
    for side in (1, -1):
        turned, fires = tie_break_nominal(nominal, head_on, 0.0, np.zeros(2), side, 0.8, np.pi / 6)
        assert fires
        np.testing.assert_allclose(turned, [1.5, side * 0.8])
    # a faster nominal turn in the chosen direction is kept
    turned, _ = tie_break_nominal(np.array([1.5, -1.2]), head_on, 0.0, np.zeros(2), 1, 0.8, np.pi / 6)
    np.testing.assert_allclose(turned, [1.5, 1.2])
    # 40 degrees off head-on is outside a 30 degree cone, inside a 45 degree one
    oblique = np.array([-np.cos(np.radians(40)), np.sin(np.radians(40)), 0.0])
    assert not tie_break_nominal(nominal, oblique, 0.0, np.zeros(2), 1, 0.8, np.pi / 6)[1]
    assert tie_break_nominal(nominal, oblique, 0.0, np.zeros(2), 1, 0.8, np.pi / 4)[1]
    # heading pi/2 turns the head-on direction with it
    assert tie_break_nominal(nominal, np.array([0.0, -1.0, 0.0]), np.pi / 2, np.zeros(2), 1, 0.8, 0.1)[1]
    # reversing away from the obstacle, or a nominal the constraint already allows: unchanged
    _, fires = tie_break_nominal(np.array([-0.5, 0.0]), head_on, 0.0, np.zeros(2), 1, 0.8, np.pi / 6)
    assert not fires
    _, fires = tie_break_nominal(np.array([0.0, 0.3]), head_on, 0.0, np.zeros(2), 1, 0.8, np.pi / 6)
    assert not fires
    # batched, with a side per robot
    turned, fires = tie_break_nominal(
        np.tile(nominal, (3, 1)), np.tile(head_on, (3, 1)), np.zeros(3), np.zeros((3, 2)),
        np.array([1, -1, 1]), 0.8, np.pi / 6,
    )  # fmt: skip
    np.testing.assert_allclose(turned[:, 1], [0.8, -0.8, 0.8])
    assert fires.all()


def test_the_tie_break_fires_exactly_where_the_nominal_drives_head_on_into_the_constraint() -> None:
    """On 5,000 random instances, against the rule written out here in numpy: it fires where the
    nominal violates the constraint and its planar motion lies within the angle of -(g1, g2) (the
    few instances within 1e-9 of either boundary may go either way); where it fires v is kept and
    w becomes side x max(|w_nom|, rate); elsewhere the nominal is unchanged."""
    omega_nom, grad, theta, dbar = random_instances(5000, seed=8)
    side = np.random.default_rng(8).choice([-1, 1], 5000)
    rate, angle = 0.7, np.pi / 4
    turned, fires = tie_break_nominal(omega_nom, grad, theta, dbar, side, rate, angle)
    a0 = grad[:, 0] * np.cos(theta) + grad[:, 1] * np.sin(theta)
    planar = np.hypot(grad[:, 0], grad[:, 1])
    c = dbar[:, 0] * planar + dbar[:, 1] * np.abs(grad[:, 2])
    violation = c - (a0 * omega_nom[:, 0] + grad[:, 2] * omega_nom[:, 1])  # > 0: violated
    cone = -np.sign(omega_nom[:, 0]) * a0 - np.cos(angle) * planar  # >= 0: head-on enough
    expected = (violation > 0) & (cone >= 0) & (omega_nom[:, 0] != 0)
    clear = (np.abs(violation) > 1e-9 * (1 + np.abs(c))) & (np.abs(cone) > 1e-9 * (1 + planar))
    assert 100 < expected.sum() < 4900 and clear.mean() > 0.99
    np.testing.assert_array_equal(fires[clear], expected[clear])
    np.testing.assert_array_equal(turned[:, 0], omega_nom[:, 0])
    np.testing.assert_array_equal(turned[~fires, 1], omega_nom[~fires, 1])
    np.testing.assert_array_equal(
        turned[fires, 1], side[fires] * np.maximum(np.abs(omega_nom[fires, 1]), rate)
    )


def test_tie_break_then_the_qp_escapes_the_head_on_standstill() -> None:
    # dV/dtheta = 0: the constraint only limits v, so every objective brakes to v = 0 and keeps
    # w at the nominal's ~0 (the equilibrium); with the tie-break it brakes while turning
    head_on, dbar = np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0])
    nominal = np.array([1.5, 0.0])
    stuck, _ = solve_filter_qp(nominal, head_on, 0.0, dbar, LO, HI, weights=(10.0, 1.0))
    assert stuck[0] < 0.02 and stuck[1] == 0.0  # v is the slack's small share
    turned, _ = tie_break_nominal(nominal, head_on, 0.0, dbar, -1, 0.8, np.pi / 6)
    escaping, _ = solve_filter_qp(turned, head_on, 0.0, dbar, LO, HI, weights=(10.0, 1.0))
    np.testing.assert_allclose(escaping, [stuck[0], -0.8])


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="control box"):
        solve_filter_qp(np.zeros((3, 2)), np.zeros((3, 3)), np.zeros(3), np.zeros((3, 2)), HI, LO)
    with pytest.raises(ValueError, match="expected omega_nom"):
        solve_filter_qp(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3), np.zeros((3, 2)), LO, HI)
    with pytest.raises(ValueError, match="slack_weight"):
        solve_filter_qp(np.zeros(2), np.zeros(3), 0.0, np.zeros(2), LO, HI, slack_weight=0.0)
    with pytest.raises(
        ValueError, match=r"weights must be two finite positive costs \(k_v, k_w\), got \[1.0, 0.0\]"
    ):
        solve_filter_qp(np.zeros(2), np.zeros(3), 0.0, np.zeros(2), LO, HI, weights=(1.0, 0.0))
    with pytest.raises(ValueError, match="side must be"):
        tie_break_nominal(np.zeros(2), np.ones(3), 0.0, np.zeros(2), 0, 0.8, 0.5)
    with pytest.raises(ValueError, match="opposed_angle"):
        tie_break_nominal(np.zeros(2), np.ones(3), 0.0, np.zeros(2), 1, 0.8, 2.0)
