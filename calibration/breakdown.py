"""Where the network's error near the boundary lies: by disturbance bound and by what it costs.

The filter decides where V changes sign, so the calibration reports the mean |V_psi - V| over the
points near the boundary (``NEAR_BOUNDARY``). This splits that figure by two properties of each
point: its environment's position disturbance bound dbar_xy, and the deficit l - V (m), how much of
the state's clearance l the disturbance costs (0 for a robot that can always stop in time; the
true V never exceeds l). A row with a large error and a positive bias is where the network rates
states safer than they are, which is what sets the calibration level.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calibration.scoring import Scores

NEAR_BOUNDARY = (-0.3, 0.5)  # m: the V range where the filter's decision changes
DISTURBANCE_EDGES = (0.0, 0.25, 0.5, 0.75, np.inf)  # m/s of dbar_xy
DEFICIT_EDGES = (-np.inf, 0.2, 0.5, 1.0, np.inf)  # m of l - V


def near_boundary(true: np.ndarray) -> np.ndarray:
    """(N,) bool: the points with V in ``NEAR_BOUNDARY``."""
    return (true > NEAR_BOUNDARY[0]) & (true < NEAR_BOUNDARY[1])


def _rows(values: np.ndarray, error: np.ndarray, edges: tuple[float, ...]) -> list[dict[str, Any]]:
    """One row per bin [lo, hi) of ``values``: its points, their mean |error| and mean error (m)."""
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        inside = (values >= lo) & (values < hi)
        count = int(inside.sum())
        rows.append(
            {
                "lo": None if np.isinf(lo) else float(lo),
                "hi": None if np.isinf(hi) else float(hi),
                "points": count,
                "mae": float(np.mean(np.abs(error[inside]))) if count else None,
                "bias": float(np.mean(error[inside])) if count else None,
            }
        )
    return rows


def bin_label(row: dict[str, Any], unit: str = "") -> str:
    """A row's bin as text: "below hi", "lo-hi" or "lo and above", with ``unit`` after the numbers."""
    unit = f" {unit}" if unit else ""
    if row["lo"] is None:
        return f"below {row['hi']:g}{unit}"
    return f"{row['lo']:g}{unit} and above" if row["hi"] is None else f"{row['lo']:g}-{row['hi']:g}{unit}"


def boundary_breakdown(scores: Scores) -> dict[str, Any]:
    """The near-boundary points' error by dbar_xy (m/s) and by deficit l - V (m).

    Returns:
        {"points": near-boundary count, "mae": their mean |V_psi - V| (m),
         "by_disturbance": rows, "by_deficit": rows}, each row {"lo", "hi", "points", "mae", "bias"}
        with None for an open edge or an empty bin; bias is the mean V_psi - V (m).
    """
    near = near_boundary(scores.true)
    error = (scores.predicted - scores.true)[near].astype(np.float64)
    deficit = scores.clearance[near] - scores.true[near]
    return {
        "points": int(near.sum()),
        "mae": float(np.mean(np.abs(error))) if near.any() else None,
        "by_disturbance": _rows(scores.disturbance_bound[near, 0], error, DISTURBANCE_EDGES),
        "by_deficit": _rows(deficit, error, DEFICIT_EDGES),
    }
