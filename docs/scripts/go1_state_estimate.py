"""The Go1's state estimate against the simulator's truth over one benchmark episode.

The trot, the planner and the filter read the estimate from the IMU and the legs
(``sim.robots.go1.state``).

    python docs/scripts/go1_state_estimate.py [docs/figures/go1_state_estimate.png] \
        --difficulty medium --trial 0 --planner PS --filter ocr --model artifacts/export/ocr_vn.onnx

Runs the benchmark's scene (seed 0, ``--difficulty``, ``--trial``) in MuJoCo for up to
``--timeout`` seconds and compares, every physics step, the estimate's ``read`` with the
simulator's truth at the same moment. Panels: the true and the estimated path over the obstacles;
the xy position error and the yaw error; the horizontal velocity error in the heading frame (each
velocity turned by its own yaw, so the frames' yaw offset does not count); the tilt error, the
angle between the estimated and the true world "up" seen from the trunk. Reads the exported
network at ``--model``; without it the OCR filter falls back to no filter (said on stdout and in
the title). Prints the RMS errors and writes the PNG (default
``docs/figures/go1_state_estimate.png``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ocr_vn.runtime import ValueFunction
from sim.benchmark.conditions import trial_condition
from sim.episode import Episode
from sim.filters import filter_kind
from sim.robots.go1.state import TrueState, TrunkState
from sim.types import EpisodeSpec

FIGURE = Path(__file__).resolve().parents[1] / "figures" / "go1_state_estimate.png"
# the columns of the log, one row per physics step
COLUMNS = ("x", "y", "yaw", "x_hat", "y_hat", "yaw_hat", "forward_err", "lateral_err", "tilt")


def heading_velocity(state: TrunkState) -> tuple[float, float]:
    """m/s, the horizontal velocity (forward, lateral) in the state's own heading frame."""
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    vx, vy = state.vel[0], state.vel[1]
    return c * vx + s * vy, -s * vx + c * vy


def log_row(estimate: TrunkState, truth: TrunkState) -> list[float]:
    """One row of ``COLUMNS``: the true and estimated planar pose (m, rad), the heading-frame
    velocity error (estimate - truth, m/s) and the tilt error (rad)."""
    forward, lateral = heading_velocity(estimate)
    true_forward, true_lateral = heading_velocity(truth)
    # rot[6:9]: the world's up axis in the trunk's frame, whatever the frames' yaw offset
    cosine = float(np.clip(np.dot(estimate.rot[6:9], truth.rot[6:9]), -1.0, 1.0))
    return [
        truth.pos[0], truth.pos[1], truth.yaw, estimate.pos[0], estimate.pos[1], estimate.yaw,
        forward - true_forward, lateral - true_lateral, math.acos(cosine),
    ]  # fmt: skip


def run(spec: EpisodeSpec, value_function: ValueFunction | None) -> tuple[np.ndarray, float, str, float]:
    """Steps the episode to its outcome or timeout, logging the estimate against the truth.

    Returns:
        (N, len(COLUMNS)) the log at the physics rate, the physics step (s), the outcome and the
        duration (s).
    """
    episode = Episode(spec, value_function)
    state = episode.controller.state
    if not state.estimated:
        raise ValueError(f"policy {spec.policy!r} reads the simulator's truth: there is no estimate to plot")
    truth = TrueState(state.scene, state.jacobians[:12])
    read, rows = state.read, []

    def read_and_log(stance: np.ndarray) -> TrunkState:
        mine = read(stance)
        rows.append(log_row(mine, truth.read(stance)))
        return mine

    state.read = read_and_log
    outcome = "timeout"
    for _ in range(episode.max_steps):
        step = episode.step()
        if step.outcome is not None:
            outcome = step.outcome
            break
    return np.array(rows), episode.controller.dt, outcome, episode.index * spec.control_period


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figure", type=Path, nargs="?", default=FIGURE, help="the PNG (default: %(default)s)")
    parser.add_argument("--difficulty", default="medium")
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--planner", default="PS")
    parser.add_argument("--filter", default="ocr")
    parser.add_argument("--policy", default="go1")
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--timeout", type=float, default=60.0, help="s, the benchmark's default")
    args = parser.parse_args(argv)
    filter_name, value_function = args.filter, None
    if filter_kind(filter_name).needs_model:
        if args.model.is_file():
            value_function = ValueFunction.load(args.model, batch_invariant=True)
        else:
            print(f"no model at {args.model}: filter {filter_name!r} replaced by 'none'")
            filter_name = "none"
    condition = trial_condition(0, args.difficulty, args.trial)
    spec = EpisodeSpec(
        condition.obstacles, payload=condition.payload, friction=condition.friction, planner=args.planner,
        policy=args.policy, filter=filter_name, timeout=args.timeout, seed=args.trial,
    )  # fmt: skip
    log, dt, outcome, duration = run(spec, value_function)
    t = np.arange(len(log)) * dt
    c = {name: log[:, k] for k, name in enumerate(COLUMNS)}
    xy_error = np.hypot(c["x_hat"] - c["x"], c["y_hat"] - c["y"])
    yaw_error = np.remainder(c["yaw_hat"] - c["yaw"] + math.pi, math.tau) - math.pi
    rms = {name: float(np.sqrt(np.mean(c[name] ** 2))) for name in ("forward_err", "lateral_err", "tilt")}
    summary = (
        f"outcome {outcome} at {duration:.1f} s; RMS velocity error forward {rms['forward_err']:.3f}, "
        f"lateral {rms['lateral_err']:.3f} m/s; RMS tilt error {rms['tilt']:.4f} rad; "
        f"max xy error {xy_error.max():.3f} m (final {xy_error[-1]:.3f}); "
        f"final yaw error {yaw_error[-1]:+.4f} rad (max |.| {np.abs(yaw_error).max():.4f})"
    )
    print(summary)

    every = max(1, round(spec.control_period / dt))  # plot at the control rate
    fig = Figure(figsize=(12, 8), layout="constrained")
    grid = fig.add_gridspec(2, 2)
    path = fig.add_subplot(grid[0, 0])
    for cx, cy, r in spec.obstacles:
        path.add_patch(Circle((cx, cy), r, color="0.6"))
    path.plot(c["x"], c["y"], "-", lw=1.2, label="true path")
    path.plot(c["x_hat"], c["y_hat"], "--", lw=1.2, label="estimated path")
    path.plot(*spec.start[:2], "ko", ms=6, label="start")
    path.plot(*spec.goal, "g*", ms=12, label="goal")
    path.plot(c["x"][-1], c["y"][-1], "rx", ms=8, label=f"end ({outcome})")
    path.set_aspect("equal")
    path.set_xlim(-6, 6)
    path.set_ylim(-5, 5)
    path.set_xlabel("x (m)")
    path.set_ylabel("y (m)")
    path.legend(fontsize=8, loc="upper left")
    position = fig.add_subplot(grid[0, 1])
    position.plot(t[::every], xy_error[::every], lw=0.9, color="C0")
    position.set_ylabel("|p_hat - p| xy (m)", color="C0")
    yaw = position.twinx()
    yaw.plot(t[::every], yaw_error[::every], lw=0.9, color="C3")
    yaw.set_ylabel("yaw error (rad)", color="C3")
    velocity = fig.add_subplot(grid[1, 0], sharex=position)
    velocity.plot(t[::every], c["forward_err"][::every], lw=0.7, label="forward")
    velocity.plot(t[::every], c["lateral_err"][::every], lw=0.7, label="lateral")
    velocity.axhline(0.0, color="k", lw=0.5)
    velocity.set_ylabel("velocity error (m/s)")
    velocity.legend(fontsize=8, loc="upper right")
    tilt = fig.add_subplot(grid[1, 1], sharex=position)
    tilt.plot(t[::every], c["tilt"][::every], lw=0.7, color="C2")
    tilt.set_ylabel("tilt error (rad)")
    for ax in (position, velocity, tilt):
        ax.set_xlabel("s")
    fell_back = "" if filter_name == args.filter else f" (no model: {args.filter} replaced)"
    fig.suptitle(
        f"Go1 state estimate vs truth: {args.planner}, filter {filter_name}{fell_back}, {args.difficulty} "
        f"scene {args.trial} (payload {condition.payload:+.2f} kg, friction {condition.friction:.2f})\n"
        f"{outcome} at {duration:.1f} s; RMS velocity error {rms['forward_err']:.3f} forward, "
        f"{rms['lateral_err']:.3f} lateral m/s; RMS tilt {rms['tilt']:.4f} rad; "
        f"max xy error {xy_error.max():.2f} m",
        fontsize=10,
    )
    fig.savefig(args.figure, dpi=110)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
