"""Benchmark of the robot-side filter (issue "Robot-side runtime").

- ``solve_filter_qp``: one robot, and per robot in a batch of 1,000;
- the whole filter step at batch 1 (ONNX Runtime value and gradient, estimator, QP), with the
  QP active every step (the worst case);
- beside it, the common alternative: torch autograd for the gradient and a cvxpy QP built anew
  each step, and the ratio.

Usage: ``python bench/bench_filter.py [--model artifacts/export/ocr_vn.onnx] [--checkpoint
artifacts/model/best.ckpt]``; both come from ``make train``; cvxpy from ``pip install -e ".[bench]"``.
"""

from __future__ import annotations

import numpy as np
import torch
from timing import latency, model_arguments, timed

from ocr_vn.checkpoint import load_network
from ocr_vn.runtime import DisturbanceEstimator, SafetyFilter, ValueFunction, solve_filter_qp


def cvxpy_step(net, state, dbar, scan, nominal, lo, hi, slack_weight):
    """The alternative: autograd for the gradient, then a cvxpy problem built for this step."""
    import cvxpy as cp

    x = torch.tensor(state[None], dtype=torch.float32, requires_grad=True)
    value = net(
        x, torch.tensor(dbar[None], dtype=torch.float32), torch.tensor(scan[None], dtype=torch.float32)
    )
    (grad,) = torch.autograd.grad(value.sum(), x)
    g = grad[0].numpy().astype(np.float64)
    omega, slack = cp.Variable(2), cp.Variable(nonneg=True)
    a = np.array([g[0] * np.cos(state[2]) + g[1] * np.sin(state[2]), g[2]])
    c = dbar[0] * np.hypot(g[0], g[1]) + dbar[1] * abs(g[2])
    problem = cp.Problem(
        cp.Minimize(cp.sum_squares(omega - nominal) + slack_weight * cp.square(slack)),
        [a @ omega - c >= -slack, omega >= lo, omega <= hi],
    )
    problem.solve()
    return omega.value


def main() -> None:
    args = model_arguments(__doc__.splitlines()[0])

    rng = np.random.default_rng(0)
    lo, hi = np.array([0.0, -2.0]), np.array([2.0, 2.0])
    n = 1000
    nominal = np.column_stack([rng.uniform(0, 2, n), rng.uniform(-2, 2, n)])
    grad, theta, dbar = (
        rng.normal(size=(n, 3)),
        rng.uniform(-np.pi, np.pi, n),
        rng.uniform([0, 0], [1, 2], (n, 2)),
    )
    index = iter(range(10**9))

    def one() -> None:
        i = next(index) % n
        solve_filter_qp(nominal[i], grad[i], theta[i], dbar[i], lo, hi)

    print(f"  solve_filter_qp, one robot:            {latency(timed(one, args.repeats * 5))}")
    batch = timed(lambda: solve_filter_qp(nominal, grad, theta, dbar, lo, hi), 200)
    print(f"  solve_filter_qp, batch of {n}: {np.median(batch) / n * 1e6:6.2f} us per robot")

    vf = ValueFunction.load(args.model, threads=1)
    estimator = DisturbanceEstimator(0.02, vf.spec.disturbance_lo, vf.spec.disturbance_hi)
    safety = SafetyFilter(vf, estimator=estimator)
    scan = np.full(vf.spec.lidar.num_rays, vf.spec.lidar.max_range)
    scan[40:60] = 0.5  # an obstacle just ahead
    pose, twist = np.zeros(3), None
    for _ in range(estimator.k + estimator.phi + 1):  # fill the estimator's history first
        twist, _ = safety(np.array([1.0, 0.0]), np.zeros(3), scan, pose=pose, applied_twist=twist)
        pose = pose + 0.02 * np.array([twist[0] * np.cos(pose[2]), twist[0] * np.sin(pose[2]), twist[1]])
    # a delta above any value makes the QP run at every step: the worst case for latency
    safety.delta = np.inf
    state = np.array([0.05, 0.0, 0.1])

    def filter_step() -> None:
        safety(np.array([2.0, 0.5]), state, scan, pose=pose, applied_twist=np.array([1.0, 0.0]))

    ours = timed(filter_step, args.repeats)
    print(f"  filter step at batch 1 (network + estimator + QP): {latency(ours)}")
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        print('  (cvxpy not installed: pip install -e ".[bench]" for the comparison)')
        return
    net = load_network(args.checkpoint).net
    bound = safety.disturbance_bound(pose, np.array([1.0, 0.0]))[0]
    theirs = timed(lambda: cvxpy_step(net, state, bound, scan, np.array([2.0, 0.5]), lo, hi, 1e3), 100)
    print(f"  autograd + cvxpy QP built each step:               {latency(theirs)}")
    print(f"  ratio (alternative / ours, medians): {np.median(theirs) / np.median(ours):.0f}x")


if __name__ == "__main__":
    main()
