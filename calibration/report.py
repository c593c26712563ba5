"""The calibration report: a Table II style table, the figures, and ``report.md``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from calibration.scoring import Scores
from data.fields import in_bounds, interpolate
from data.geometry import LidarSpec, from_origin_frame, gradient_to_origin_frame, render_scan
from data.pairs import PreparedEnvironment
from data.settings import GridSpec
from ocr_vn.siren import OCRValueNetwork


def plot_scores(scores: Scores, levels: list[dict[str, Any]], path: Path) -> None:
    """Histogram of the scores with a line at each delta."""
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.hist(scores.scores, bins=200, color="0.5", log=True)
    for level, color in zip(levels, colormaps["viridis"](np.linspace(0.1, 0.9, len(levels))), strict=True):
        ax.axvline(
            level["delta"], color=color, label=f"eps = {level['eps']:g}: delta = {level['delta']:.3f} m"
        )
    ax.set_xlabel("score V_psi - V (m); positive over-estimates safety")
    ax.set_ylabel("points")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_predicted_vs_true(scores: Scores, path: Path) -> None:
    """Density of (V, V_psi) with the identity line."""
    fig = Figure(figsize=(5, 5))
    ax = fig.subplots()
    ax.hexbin(scores.true, scores.predicted, gridsize=80, bins="log", cmap="viridis", mincnt=1)
    lo = float(min(scores.true.min(), scores.predicted.min()))
    hi = float(max(scores.true.max(), scores.predicted.max()))
    ax.plot([lo, hi], [lo, hi], "r-", lw=1, label="V_psi = V")
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("true V (m)")
    ax.set_ylabel("predicted V_psi (m)")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_value_slices(
    net: OCRValueNetwork,
    environment: PreparedEnvironment,
    grid: GridSpec,
    lidar: LidarSpec,
    origin: np.ndarray,
    radius: float,
    path: Path,
) -> None:
    """True and predicted V and grad V around one origin at theta_r = 0, with its scan (paper Fig. 3).

    The true value is drawn over a 3 x ``radius`` window; the prediction only within ``radius`` of
    the origin, where the network was trained.
    """
    scan = render_scan(origin[None], environment.obstacles, lidar)
    window = 3 * radius
    axis = np.linspace(-window, window, 91)
    px, py = np.meshgrid(axis, axis, indexing="xy")
    relative = np.stack([px.ravel(), py.ravel(), np.zeros(px.size)], axis=-1)
    world = from_origin_frame(relative, np.broadcast_to(origin, relative.shape))
    near = np.hypot(px, py).ravel() <= radius
    on_grid = in_bounds(grid, world)
    labels = np.full((len(world), 4), np.nan, dtype=np.float32)
    labels[on_grid] = interpolate(environment.field, grid, world[on_grid])
    true_value = labels[:, 0]
    true_grad = gradient_to_origin_frame(labels[:, 1:], np.full(len(world), origin[2]))
    n = len(relative)
    dbar = np.broadcast_to(environment.disturbance_bound.astype(np.float32), (n, 2)).copy()
    value, grad = net.value_and_grad(
        torch.from_numpy(relative.astype(np.float32)),
        torch.from_numpy(dbar),
        torch.from_numpy(np.repeat(scan, n, 0).astype(np.float32)),
    )
    predicted_value, predicted_grad = value.detach().numpy(), grad.detach().numpy()
    hits = scan[0] < lidar.max_range
    # the scan's hit points in the origin frame (the sensor offset is left out of the picture)
    points = np.stack([np.cos(lidar.bearings()), np.sin(lidar.bearings())], -1) * scan[0, :, None]
    limits = [
        min(np.nanmin(true_value), predicted_value[near].min()),
        max(np.nanmax(true_value), predicted_value[near].max()),
    ]
    fig = Figure(figsize=(11, 5))
    axes = fig.subplots(1, 2, sharey=True)
    for ax, name, v, g, shown_where in (
        (axes[0], "true V", true_value, true_grad, on_grid),
        (axes[1], "predicted V_psi", predicted_value, predicted_grad, near),
    ):
        shown = np.where(shown_where, v, np.nan).reshape(px.shape)
        g = np.where(shown_where[:, None], g, np.nan)
        mesh = ax.pcolormesh(px, py, shown, vmin=limits[0], vmax=limits[1], cmap="RdYlGn", shading="auto")
        ax.contour(px, py, shown, levels=[0.0], colors="k", linewidths=1.5)
        step = 7
        ax.quiver(
            px[::step, ::step],
            py[::step, ::step],
            g[:, 0].reshape(px.shape)[::step, ::step],
            g[:, 1].reshape(px.shape)[::step, ::step],
            color="0.2",
            scale=25,
        )
        ax.scatter(points[hits, 0], points[hits, 1], s=6, c="b", label="scan hits")
        ax.add_patch(Circle((0, 0), radius, fill=False, ls="--", color="0.3"))
        ax.set_xlim(-window, window)
        ax.set_ylim(-window, window)
        ax.set_aspect("equal")
        ax.set_title(f"{name} at theta_r = 0, origin frame")
        ax.set_xlabel("px_r (m)")
    axes[0].set_ylabel("py_r (m)")
    axes[1].legend(loc="lower right")
    fig.colorbar(mesh, ax=axes, shrink=0.8, label="m; black line: V = 0")
    fig.savefig(path, dpi=120)


def write_report(summary: dict[str, Any], figures: dict[str, str], path: Path) -> None:
    """``report.md`` with the calibration table in the layout of the paper's Table II."""
    lines = [
        "# Calibration of the OCR value network",
        "",
        f"N = {summary['num_points']:,} points within {summary['calib_radius']} m of origins in "
        f"{summary['num_environments']} validation environments; beta = {summary['beta']:g}.",
        "",
        "| eps | outliers k | delta (m) |",
        "| --- | --- | --- |",
        *(f"| {level['eps']:g} | {level['k']:,} | {level['delta']:.3f} |" for level in summary["levels"]),
        "",
        f"Deployed: delta = {summary['deployed']['delta']:.3f} m (eps = {summary['deployed']['eps']:g}). "
        f"Scores V_psi - V: mean {summary['score_mean']:.3f} m, std {summary['score_std']:.3f} m, "
        f"max {summary['score_max']:.3f} m.",
        "",
        f"Model: `{summary['model']}` (sha256 {summary['model_sha256'][:16]}...); data manifest sha256 "
        f"{summary['data_manifest_sha256'][:16]}....",
        "",
    ]
    for title, name in figures.items():
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    path.write_text("\n".join(lines))
