"""Benchmark of the robot-side filter: its QP, its whole step, and the usual alternative to each.

- ``solve_filter_qp``: one robot, and per robot in a batch of 1,000, for the paper objective
  and the weighted one;
- the whole filter step at batch 1 (ONNX Runtime value and gradient, estimator, QP), with the
  QP active every step (the worst case), on the deployed model and on the paper-size one
  (4 x 512), for each objective (``paper``, ``weighted``, ``turn``); on the robot's default (a
  lone query is one row) and, beside it, padded to a whole SIMD packet as the simulator's
  ``batch_invariant`` model runs it;
- beside each, the common alternative: torch autograd for the gradient and a cvxpy QP built anew
  each step, and the ratio.

Usage: ``python bench/bench_filter.py [--model artifacts/export/ocr_vn.onnx] [--checkpoint
artifacts/model/best.ckpt]``; both come from ``make train``. Without them the benchmark exports
randomly initialised networks of the default size (``conf/model/siren.yaml``, 3 x 256) and of
the paper's: latency depends on the sizes, not on the weights. cvxpy comes from
``pip install -e ".[bench]"``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch
from timing import latency, model_arguments, timed

from ocr_vn.runtime import DisturbanceEstimator, SafetyFilter, ValueFunction, solve_filter_qp
from ocr_vn.siren import OCRValueNetwork, network_kwargs
from ocr_vn.spec import DeploymentSpec

DEFAULT_SIZE = (3, 256)  # depth, width of conf/model/siren.yaml
PAPER_SIZE = (4, 512)
NOMINAL = np.array([2.0, 0.5])
STATE = np.array([0.05, 0.0, 0.1])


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


def random_model(depth: int, width: int, folder: Path) -> tuple[Path, OCRValueNetwork]:
    """A randomly initialised network of this size, exported with a placeholder calibration."""
    from export.graph import export_at_level

    spec = DeploymentSpec()
    torch.manual_seed(0)
    net = OCRValueNetwork(width=width, depth=depth, **network_kwargs(spec)).eval()
    path = export_at_level(net, spec, 0.0, folder / f"random_{depth}x{width}.onnx", "random weights (bench)")
    return path, net


def filter_step_timing(
    path: Path, repeats: int, objective: str = "paper", batch_invariant: bool = False
) -> tuple[np.ndarray, dict]:
    """Seconds per whole filter step (repeats,), and the inputs the alternative should see."""
    vf = ValueFunction.load(path, threads=1, batch_invariant=batch_invariant)
    estimator = DisturbanceEstimator(0.02, vf.spec.disturbance_lo, vf.spec.disturbance_hi)
    safety = SafetyFilter(vf, estimator=estimator, objective=objective)
    scan = np.full(vf.spec.lidar.num_rays, vf.spec.lidar.max_range)
    scan[40:60] = 0.5  # an obstacle just ahead
    pose, twist = np.zeros(3), None
    for _ in range(estimator.k + estimator.phi + 1):  # fill the estimator's history first
        twist, _ = safety(np.array([1.0, 0.0]), np.zeros(3), scan, pose=pose, applied_twist=twist)
        pose = pose + 0.02 * np.array([twist[0] * np.cos(pose[2]), twist[0] * np.sin(pose[2]), twist[1]])
    # a delta above any value makes the QP run at every step: the worst case for latency
    safety.delta = np.inf
    applied = np.array([1.0, 0.0])

    def step() -> None:
        safety(NOMINAL, STATE, scan, pose=pose, applied_twist=applied)

    seconds = timed(step, repeats)
    bound = safety.disturbance_bound(pose, applied)[0]
    box = (vf.spec.control.lo, vf.spec.control.hi)
    return seconds, {"scan": scan, "bound": bound, "box": box}


def main() -> None:
    args = model_arguments(__doc__.splitlines()[0])
    torch.set_num_threads(1)  # the alternative on one thread, as ONNX Runtime runs ours

    rng = np.random.default_rng(0)
    lo, hi = np.array([0.0, -2.0]), np.array([2.0, 2.0])
    n = 1000
    nominal = np.column_stack([rng.uniform(0, 2, n), rng.uniform(-2, 2, n)])
    grad, theta, dbar = (
        rng.normal(size=(n, 3)),
        rng.uniform(-np.pi, np.pi, n),
        rng.uniform([0, 0], [1, 2], (n, 2)),
    )
    for name, weights in (("paper", None), ("weighted (10, 1)", (10.0, 1.0))):
        index = iter(range(10**9))

        def one(weights=weights, index=index) -> None:
            i = next(index) % n
            solve_filter_qp(nominal[i], grad[i], theta[i], dbar[i], lo, hi, weights=weights)

        single = latency(timed(one, args.repeats * 5))
        batch = timed(lambda w=weights: solve_filter_qp(nominal, grad, theta, dbar, lo, hi, weights=w), 100)
        print(
            f"  solve_filter_qp {name:16s}: one robot {single}; "
            f"batch of {n}: {np.median(batch) / n * 1e6:5.2f} us per robot"
        )

    try:
        import cvxpy  # noqa: F401
    except ImportError:
        cvxpy = None
        print('  (cvxpy not installed: pip install -e ".[bench]" for the comparison)')
    with tempfile.TemporaryDirectory() as folder:
        models = []
        if args.model.is_file() and args.checkpoint.is_file():
            from ocr_vn.checkpoint import load_network

            models.append(("deployed model", args.model, load_network(args.checkpoint).net))
        else:
            print(f"  ({args.model} or {args.checkpoint} missing: random networks of the same sizes)")
            models.append(
                (f"default {DEFAULT_SIZE[0]} x {DEFAULT_SIZE[1]}",)
                + random_model(*DEFAULT_SIZE, Path(folder))
            )
        models.append((f"paper {PAPER_SIZE[0]} x {PAPER_SIZE[1]}",) + random_model(*PAPER_SIZE, Path(folder)))
        for name, path, net in models:
            ours, inputs = filter_step_timing(path, args.repeats)
            print(f"  {name}: filter step at batch 1 (network + estimator + QP): {latency(ours)}")
            padded, _ = filter_step_timing(path, args.repeats, batch_invariant=True)
            print(f"  {name}: same, padded to a packet (the simulator's):  {latency(padded)}")
            for objective in ("weighted", "turn"):
                seconds, _ = filter_step_timing(path, args.repeats, objective=objective)
                print(f"  {name}: same, objective={objective!r}: {latency(seconds)}")
            if cvxpy is None:
                continue
            lo, hi = inputs["box"]
            theirs = timed(
                lambda net=net, inputs=inputs, lo=lo, hi=hi: cvxpy_step(
                    net, STATE, inputs["bound"], inputs["scan"], NOMINAL, lo, hi, 1e3
                ),
                100,
            )
            print(f"  {name}: autograd + cvxpy QP built each step:               {latency(theirs)}")
            print(
                f"  {name}: ratio (alternative / ours, medians): {np.median(theirs) / np.median(ours):.0f}x"
            )


if __name__ == "__main__":
    main()
