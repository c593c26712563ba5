"""The calibration report: a Table II style table, the figures, and ``report.md``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from calibration.breakdown import bin_label
from calibration.scoring import Scores
from calibration.statistics import statistic
from data.fields import in_bounds, interpolate
from data.geometry import LidarSpec, from_origin_frame, gradient_to_origin_frame, render_scan
from data.pairs import PreparedEnvironment
from data.settings import GridSpec
from ocr_vn.siren import OCRValueNetwork
from ocr_vn.utils import atomic_write_text


def plot_scores(scores: Scores, table: dict[str, dict[str, Any]], clip: float, path: Path) -> None:
    """One histogram per statistic, with a line at each finite delta."""
    fig = Figure(figsize=(12, 7), layout="constrained")
    for ax, (name, entry) in zip(fig.subplots(2, 2).ravel(), table.items(), strict=True):
        samples = statistic(name, scores.predicted, scores.true, clip)
        samples = samples[np.isfinite(samples)]
        ax.hist(samples, bins=200, color="0.5", log=True)
        rows = entry["levels"]
        for row, color in zip(rows, colormaps["viridis"](np.linspace(0.1, 0.9, len(rows))), strict=True):
            if row["delta"] is not None:
                ax.axvline(row["delta"], color=color, label=f"eps {row['eps']:g}: delta {row['delta']:.3f} m")
        ax.set_title(f"{name} (N = {entry['num_points']:,})")
        ax.set_xlabel("statistic (m); larger over-estimates safety")
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)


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


def _delta(row: dict[str, Any]) -> str:
    if row["delta"] is None:
        # too few points for (eps, beta), or fewer unsafe points than outliers: any level bounds it
        return "n/a" if "note" in row else "-inf (any level)"
    return f"{row['delta']:.3f}"


def _interval(row: dict[str, Any]) -> str:
    if not row.get("interval"):  # too few points, or no resample large enough
        return "n/a"
    lo, hi = ("-inf" if v is None else f"{v:.3f}" for v in row["interval"])
    failed = f" ({row['bootstrap_failed']} resamples too small)" if row["bootstrap_failed"] else ""
    return f"[{lo}, {hi}]{failed}"


def _above(row: dict[str, Any]) -> str:
    if "concentration" not in row:
        return "n/a"
    c = row["concentration"]
    return f"{c['above']:,} in {c['environments']} (most {c['largest']:,})" if c["above"] else "none"


def _held_out(row: dict[str, Any]) -> str:
    check = row.get("held_out")
    if check is None:
        return row.get("note", "n/a").split(";")[0]
    return (
        f"{check['rate']:.4f} [{check['lo']:.4f}, {check['hi']:.4f}] of {check['points']:,} "
        f"({check['environments_with_events']} of {check['environments']} environments)"
    )


def _breakdown_lines(breakdown: dict[str, Any]) -> list[str]:
    """The near-boundary error by dbar_xy and by deficit l - V, as two markdown tables."""
    lines = [
        "Where that error lies: the near-boundary points split by their environment's dbar_xy and by the "
        "deficit l - V, the part of the state's clearance l that the disturbance costs (V <= l, up to the "
        "grid's interpolation). A positive bias rates states safer than they are.",
        "",
    ]
    for key, title, unit in (("by_disturbance", "dbar_xy", "m/s"), ("by_deficit", "l - V", "m")):
        lines += [f"| {title} | points | mean abs error (m) | bias (m) |", "| --- | --- | --- | --- |"]
        for row in breakdown[key]:
            mae = "n/a" if row["mae"] is None else f"{row['mae']:.3f}"
            bias = "n/a" if row["bias"] is None else f"{row['bias']:+.3f}"
            lines.append(f"| {bin_label(row, unit)} | {row['points']:,} | {mae} | {bias} |")
        lines.append("")
    return lines


def write_report(summary: dict[str, Any], figures: dict[str, str], path: Path) -> None:
    """``report.md``: every statistic for each eps (the paper's Table II layout) with the bootstrap
    interval of its delta, what each guarantees, and its event's frequency on the test split."""
    deployed = summary["deployed"]
    test = summary["test"]
    coverage = summary["bootstrap"]["delta_coverage"]
    lines = [
        "# Calibration of the OCR value network",
        "",
        f"N = {summary['num_points']:,} independent points ({summary['distribution']}) of the "
        f"{summary['num_environments']} calib environments: each point draws its environment uniformly, "
        f"its own origin, the scan at that origin and one state within {summary['calib_radius']} m of it. "
        f"beta = {summary['beta']:g}; {summary['unsafe_fraction']:.1%} of the points unsafe (V <= 0). "
        f"Interval of delta: {coverage:.0%} percentile interval over {summary['bootstrap']['reps']:,} "
        f"resamples of whole calib environments. Test split: {test['points_per_environment']:,} points "
        f"in each of {test['num_environments']} environments that no stage fitted, selected or "
        f"calibrated on; its rates carry a 95 % interval over resamples of whole test environments "
        f"(with events in fewer than about 5 environments that interval is too narrow).",
        "",
        f"| statistic | eps | N | outliers k | delta (m) | {coverage:.0%} interval (m) "
        "| points above delta, in environments | test event rate [95 % interval] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, entry in summary["statistics"].items():
        for row in entry["levels"]:
            k = "n/a" if row["k"] is None else f"{row['k']:,}"
            cells = [name, f"{row['eps']:g}", f"{row['num_points']:,}", k, _delta(row)]
            cells += [_interval(row), _above(row), _held_out(row)]
            lines.append(f"| {' | '.join(cells)} |")
    lines += ["", "What each guarantees, with probability at least 1 - beta over the calibration draw:", ""]
    lines += [f"- `{name}`: {entry['guarantee']}" for name, entry in summary["statistics"].items()]
    mae = summary["near_boundary_mae"]
    lines += [
        "",
        f"Deployed: delta = {deployed['delta']:.3f} m, the `{deployed['score']}` statistic at eps = "
        f"{deployed['eps']:g} (N = {deployed['num_points']:,}). Paper scores V_psi - V: mean "
        f"{summary['score_mean']:.3f} m, std {summary['score_std']:.3f} m, max {summary['score_max']:.3f} m; "
        f"mean |V_psi - V| near the boundary (-0.3 < V < 0.5 m): "
        f"{'n/a' if mae is None else f'{mae:.3f} m'}.",
        "",
        *_breakdown_lines(summary["near_boundary_breakdown"]),
        f"Model: `{summary['model']}` (sha256 {summary['model_sha256'][:16]}...); calib manifest sha256 "
        f"{summary['data_manifest_sha256'][:16]}..., test manifest sha256 "
        f"{summary['test_manifest_sha256'][:16]}....",
        "",
    ]
    for title, name in figures.items():
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    atomic_write_text(path, "\n".join(lines))
