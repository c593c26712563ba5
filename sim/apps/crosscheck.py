"""``python -m sim.apps.crosscheck``: the calibration levels of an exported model, re-measured on
independent points drawn by code of its own (docs/calibration.md).

It reads only the grid store's files (``manifest.json``, ``env_NNNNNN.npz``) and the ONNX file,
and shares no sampling, interpolation or scoring code with ``calibration`` or ``data.pairs``:

- environment: each point picks one of the split's environments uniformly (i.i.d. points);
- origin: ``uniform``: (px, py) uniform over the free part of |px|, |py| < ego_radius (clearance
  l > 0, robot radius included), by rejection; ``near_mix``: with probability ``near_fraction``
  uniform over the band 0 < l < near_distance of that square instead (the area-uniform reading
  of conf/data's near_fraction 0.5, near_distance 1 m; ``data.pairs`` picks an obstacle, then a
  clearance, which weighs small obstacles' bands more); theta uniform in [-pi, pi);
- scan: MuJoCo's ray cast (``sim.lidar.MujocoLidar``) on a disc scene of the obstacles;
- state: uniform in the disc of the model's calibration radius around the origin, theta uniform
  (no visibility test is needed: the radius is below the robot's, so no obstacle lies in between);
- V: trilinear interpolation of the stored grid (scipy, theta periodic: its axis holds
  -pi + j 2 pi / Ntheta, and +pi is a copy of -pi);
- V_psi: the ONNX file through ``ocr_vn.runtime.ValueFunction``.

Per split, origin mode and seed it prints N, the paper level delta(eps) (Theorem 1's order
statistic of V_psi - V), the conditional level (of V_psi over the unsafe points V <= 0), the mean
|V_psi - V| near the boundary (-0.3 < V < 0.5 m) and how often unsafe points pass the deployed
test V_psi > delta, with a 95 % Wilson interval (points as independent) and a 95 % interval over
resamples of the split's whole environments (wider where events sit in few of them). Before that
it compares its MuJoCo scans with ``data.geometry``'s exact renderer at a few origins. Writes
``crosscheck.json`` and ``crosscheck.md`` to output_dir.

python -m sim.apps.crosscheck onnx=/tmp/model.onnx num_points=100000 seeds=[0,1]
"""

from __future__ import annotations

import json
import logging
import math
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf
from scipy.interpolate import RegularGridInterpolator
from scipy.special import gammaln

from data.geometry import render_scan
from ocr_vn.runtime import ValueFunction
from ocr_vn.spec import LidarSpec
from ocr_vn.utils import wilson_interval
from sim.arena import SceneSpec
from sim.lidar import MujocoLidar
from sim.robots.disc import DiscScene

log = logging.getLogger(__name__)

NEAR_BOUNDARY = (-0.3, 0.5)  # m, the band of V where the filter decides (calibration's MAE band)
ORIGIN_MODES = ("uniform", "near_mix")


@dataclass(frozen=True)
class Environment:
    """One stored environment: obstacles (n, 3) (cx, cy, r) m, disturbance bound (2,), value grid."""

    index: int
    obstacles: np.ndarray
    disturbance_bound: np.ndarray
    value: np.ndarray


class ValueGrid:
    """Trilinear V(px, py, theta) of one environment's (Nx, Ny, Ntheta) grid, theta periodic.

    Args:
        value: (Nx, Ny, Ntheta) m on the manifest's grid: px, py from lo to hi inclusive, theta
            from lo = -pi in steps of 2 pi / Ntheta (hi excluded, hj_reachability's convention).
        lo, hi: (3,) the grid's corners.
    """

    def __init__(self, value: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        nx, ny, nt = value.shape
        axes = (
            np.linspace(lo[0], hi[0], nx),
            np.linspace(lo[1], hi[1], ny),
            lo[2] + (hi[2] - lo[2]) * np.arange(nt + 1) / nt,  # the last node repeats the first
        )
        padded = np.concatenate([value, value[:, :, :1]], axis=2).astype(np.float64)
        self._lo_theta, self._period = float(lo[2]), float(hi[2] - lo[2])
        self._interpolate = RegularGridInterpolator(axes, padded, method="linear", bounds_error=True)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """V (K,) in m at world states (K, 3); px, py must lie on the grid (else ValueError)."""
        states = np.array(states, dtype=np.float64)
        states[:, 2] = self._lo_theta + np.mod(states[:, 2] - self._lo_theta, self._period)
        return self._interpolate(states)


def read_split(root: Path) -> tuple[dict[str, Any], list[Environment]]:
    """The manifest and every environment of one split folder, read with numpy and json only."""
    manifest_path = root / "manifest.json"
    if not manifest_path.is_file():
        raise FileNotFoundError(f"no grid store at {root}: manifest.json is missing (run `make data`)")
    manifest = json.loads(manifest_path.read_text())
    environments = []
    for index in range(manifest["num_environments"]):
        path = root / f"env_{index:06d}.npz"
        if not path.is_file():
            continue
        with np.load(path, allow_pickle=False) as stored:
            obstacles = np.asarray(stored["obstacles"], dtype=np.float64).reshape(-1, 3)
            if not (np.all(np.isfinite(obstacles)) and np.all(obstacles[:, 2] > 0)):
                raise ValueError(f"{path}: obstacles must be finite circles of positive radius")
            environments.append(
                Environment(index, obstacles, np.asarray(stored["disturbance_bound"]), stored["value"])
            )
    if not environments:
        raise ValueError(f"the split at {root} holds no environments; run `make data`")
    return manifest, environments


def clearance(points: np.ndarray, obstacles: np.ndarray, robot_radius: float) -> np.ndarray:
    """(K,) l: the gap (m) between the robot's disc at points (K, 2) and the nearest obstacle."""
    gaps = np.hypot(*(points[:, None, :] - obstacles[None, :, :2]).transpose(2, 0, 1)) - obstacles[:, 2]
    return gaps.min(axis=1) - robot_radius


def _reject(
    rng: np.random.Generator,
    obstacles: np.ndarray,
    count: int,
    half_side: float,
    robot_radius: float,
    band: float,
    rounds: int,
) -> np.ndarray:
    """Up to ``count`` positions (k, 2) uniform over {|p| < half_side, 0 < l < band} by rejection."""
    found = np.empty((0, 2))
    for _ in range(rounds):
        if len(found) == count:
            break
        candidates = rng.uniform(-half_side, half_side, size=(8 * count + 64, 2))
        gap = clearance(candidates, obstacles, robot_radius)
        found = np.concatenate([found, candidates[(gap > 0) & (gap < band)]])[:count]
    return found


def draw_origins(
    rng: np.random.Generator,
    obstacles: np.ndarray,
    count: int,
    near_fraction: float,
    near_distance: float,
    ego_radius: float,
    robot_radius: float,
    rounds: int = 50,
) -> tuple[np.ndarray, int]:
    """(count, 3) origin poses and how many near draws fell back to free space.

    Each origin is near (area-uniform over 0 < l < near_distance) with probability ``near_fraction``,
    else area-uniform over l > 0, inside |px|, |py| < ego_radius; theta uniform in [-pi, pi).
    A near draw whose band holds no room in the square (obstacles only outside it) is drawn free.

    Raises:
        ValueError: when the square holds no free space in ``rounds`` rounds.
    """
    near = int(rng.binomial(count, near_fraction))
    close = _reject(rng, obstacles, near, ego_radius, robot_radius, near_distance, rounds)
    free_count = count - len(close)
    free = _reject(rng, obstacles, free_count, ego_radius, robot_radius, np.inf, rounds)
    if len(free) < free_count:
        raise ValueError(f"found only {len(free)} of {free_count} free origins in |p| < {ego_radius} m")
    positions = np.concatenate([close, free])[rng.permutation(count)]
    return np.column_stack([positions, rng.uniform(-np.pi, np.pi, count)]), near - len(close)


def draw_states(rng: np.random.Generator, origins: np.ndarray, radius: float) -> np.ndarray:
    """(K, 3) world states uniform in the disc of ``radius`` m around each origin (K, 3), theta uniform."""
    distance = radius * np.sqrt(rng.random(len(origins)))
    bearing = rng.uniform(-np.pi, np.pi, len(origins))
    return np.column_stack(
        [
            origins[:, 0] + distance * np.cos(bearing),
            origins[:, 1] + distance * np.sin(bearing),
            rng.uniform(-np.pi, np.pi, len(origins)),
        ]
    )


def relative_states(states: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """x_r (K, 3): R(-theta_o) (p - p_o) and theta - theta_o wrapped to [-pi, pi)."""
    dx, dy = (states[:, :2] - origins[:, :2]).T
    c, s = np.cos(origins[:, 2]), np.sin(origins[:, 2])
    theta = np.mod(states[:, 2] - origins[:, 2] + np.pi, 2 * np.pi) - np.pi
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, theta])


def outlier_count(n: int, eps: float, beta: float) -> int | None:
    """Theorem 1's k = max {k : P(Binomial(n, eps) <= k) <= beta}, or None where no k >= 0 qualifies.

    The binomial CDF is summed exactly in log space over every k (n log-terms, fine up to ~1e7).
    """
    i = np.arange(n + 1)
    log_pmf = gammaln(n + 1) - gammaln(i + 1) - gammaln(n - i + 1) + i * math.log(eps)
    log_pmf += (n - i) * math.log1p(-eps)
    qualifying = np.flatnonzero(np.logaddexp.accumulate(log_pmf) <= math.log(beta))
    return int(qualifying[-1]) if len(qualifying) else None


def order_statistic(samples: np.ndarray, k: int) -> float:
    """delta: the (N - k)-th smallest of N samples (1-based), so at most k samples exceed it."""
    return float(np.sort(np.asarray(samples, dtype=np.float64))[len(samples) - k - 1])


def level(samples: np.ndarray, eps: float, beta: float) -> dict[str, Any]:
    """{"eps", "n", "k", "delta" (m, None when N is too small for (eps, beta))}."""
    k = outlier_count(len(samples), eps, beta) if len(samples) else None
    delta = None if k is None else order_statistic(samples, k)
    return {"eps": eps, "n": len(samples), "k": k, "delta": delta}


def environment_bootstrap(
    events: np.ndarray,
    members: np.ndarray,
    labels: np.ndarray,
    environments: np.ndarray,
    reps: int,
    seed: int = 0,
    coverage: float = 0.95,
) -> tuple[float, float]:
    """Percentile interval of a rate sum(events) / sum(members) over resamples of whole environments.

    Points share environments, and events cluster in a few of them, so the Wilson interval (which
    treats points as independent) is too narrow for the split's environment distribution: here each
    resample draws the split's M environments with replacement and keeps all points of each.

    Args:
        events, members: (N,) bool per point (events must be members).
        labels: (N,) the environment of each point; environments: (M,) all of the split's.
    """
    position = np.searchsorted(environments, labels)
    if not np.array_equal(environments[position], labels):
        raise ValueError("every point's environment must be among the split's environments")
    per_events = np.bincount(position, weights=events, minlength=len(environments))
    per_members = np.bincount(position, weights=members, minlength=len(environments))
    m = len(environments)
    weights = np.random.default_rng(seed).multinomial(m, np.full(m, 1 / m), size=reps)
    counts = weights @ per_members
    rates = (weights @ per_events)[counts > 0] / counts[counts > 0]
    tail = 50 * (1 - coverage)
    lo, hi = np.percentile(rates, [tail, 100 - tail])
    return (float(lo), float(hi))


class SplitSampler:
    """Draws scored points from one split: each environment's scene and grid are built once.

    Args:
        environments: the split's environments.
        manifest: the split's manifest (grid corners, robot radius).
        model: the exported model (LiDAR spec, calibration radius).
    """

    def __init__(self, environments: list[Environment], manifest: dict[str, Any], model: ValueFunction):
        self.environments = environments
        self.model = model
        self.robot_radius = float(manifest["environments"]["robot_radius"])
        self.lo, self.hi = np.asarray(manifest["grid"]["lo"]), np.asarray(manifest["grid"]["hi"])
        if manifest["grid"]["periodic_dims"] != [2]:
            raise ValueError(f"expected theta (axis 2) periodic, the manifest says {manifest['grid']}")
        self._built: dict[int, tuple[MujocoLidar, ValueGrid]] = {}

    def tools(self, position: int) -> tuple[MujocoLidar, ValueGrid]:
        """The MuJoCo LiDAR and the value grid of environment ``position`` of the split."""
        if position not in self._built:
            env = self.environments[position]
            scene = DiscScene.build(SceneSpec(obstacles=env.obstacles, robot_radius=self.robot_radius))
            grid = ValueGrid(env.value, self.lo, self.hi)
            self._built[position] = (MujocoLidar(scene, self.model.spec.lidar), grid)
        return self._built[position]

    def sample(
        self,
        rng: np.random.Generator,
        num_points: int,
        near_fraction: float,
        near_distance: float,
        ego_radius: float,
        radius: float,
        chunk: int = 65_536,
    ) -> dict[str, np.ndarray | int]:
        """``num_points`` i.i.d. points: "predicted", "true" (N,) m, "environment" (N,) store
        index, and "fallbacks", the near draws that found no band and were drawn free. The model
        sees ``chunk`` points at a time (its activations, not the points, set the memory)."""
        chosen = rng.integers(len(self.environments), size=num_points)
        states, bounds, scans, true, labels, fallbacks = [], [], [], [], [], 0
        for position in np.unique(chosen):
            env, count = self.environments[position], int(np.count_nonzero(chosen == position))
            lidar, grid = self.tools(position)
            origins, fell_back = draw_origins(
                rng, env.obstacles, count, near_fraction, near_distance, ego_radius, self.robot_radius
            )
            fallbacks += fell_back
            world = draw_states(rng, origins, radius)
            states.append(relative_states(world, origins))
            scans.append(np.stack([lidar.scan(origin) for origin in origins]))
            bounds.append(np.broadcast_to(env.disturbance_bound, (count, 2)))
            true.append(grid(world))
            labels.append(np.full(count, env.index))
        inputs = [np.concatenate(parts) for parts in (states, bounds, scans)]
        predicted = [
            self.model(*(array[i : i + chunk] for array in inputs))[0] for i in range(0, num_points, chunk)
        ]
        return {
            "predicted": np.concatenate(predicted).astype(np.float64),
            "true": np.concatenate(true),
            "environment": np.concatenate(labels),
            "fallbacks": fallbacks,
        }


def scan_agreement(sampler: SplitSampler, rng: np.random.Generator, count: int, ego_radius: float) -> float:
    """The largest |MuJoCo scan - exact scan| (m) over ``count`` free origins of the split's first
    environments (``data.geometry.render_scan``, the renderer the training pairs use)."""
    worst = 0.0
    lidar_spec: LidarSpec = sampler.model.spec.lidar
    for i in range(count):
        position = i % len(sampler.environments)
        obstacles = sampler.environments[position].obstacles
        origin, _ = draw_origins(rng, obstacles, 1, 0.5, 1.0, ego_radius, sampler.robot_radius)
        mujoco_scan = sampler.tools(position)[0].scan(origin[0])
        worst = max(worst, float(np.max(np.abs(mujoco_scan - render_scan(origin[0], obstacles, lidar_spec)))))
    return worst


def summarize(
    points: dict[str, Any], eps: list[float], beta: float, delta: float, environments: np.ndarray, reps: int
) -> dict[str, Any]:
    """One table row: the paper and conditional levels, the near-boundary MAE, the deployed pass
    rate with its Wilson and environment-bootstrap intervals (``environments``: the split's, sorted)."""
    predicted, true = points["predicted"], points["true"]
    unsafe = true <= 0
    near = (true > NEAR_BOUNDARY[0]) & (true < NEAR_BOUNDARY[1])
    passed = unsafe & (predicted > delta)
    lo, hi = wilson_interval(int(passed.sum()), int(unsafe.sum()))
    bootstrap = environment_bootstrap(passed, unsafe, points["environment"], environments, reps)
    return {
        "n": len(true),
        "unsafe": int(unsafe.sum()),
        "paper": [level(predicted - true, e, beta) for e in eps],
        "conditional": [level(predicted[unsafe], e, beta) for e in eps],
        "near_boundary_n": int(near.sum()),
        "near_boundary_mae": float(np.mean(np.abs(predicted[near] - true[near]))) if near.any() else None,
        "pass_events": int(passed.sum()),
        "pass_rate": float(passed.sum() / unsafe.sum()) if unsafe.any() else None,
        "pass_interval": [lo, hi],
        "pass_bootstrap": list(bootstrap),
        "pass_environments": len(np.unique(points["environment"][passed])),
        "fallbacks": points["fallbacks"],
    }


def _delta_text(entry: dict[str, Any]) -> str:
    return "n/a" if entry["delta"] is None else f"{entry['delta']:.3f}"


def markdown(result: dict[str, Any]) -> str:
    """The table of ``crosscheck`` as markdown, one row per split, origin mode and seed."""
    eps = result["eps"]
    header = (
        ["split", "origins", "seed", "N", "unsafe"]
        + [f"paper delta({e:g}) m" for e in eps]
        + [f"conditional delta({e:g}) m" for e in eps]
        + ["near-boundary MAE m", f"unsafe passing V_psi > {result['delta']:.3f} [Wilson] [environments]"]
    )
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for row in result["rows"]:
        mae = "n/a" if row["near_boundary_mae"] is None else f"{row['near_boundary_mae']:.3f}"
        rate = "n/a" if row["pass_rate"] is None else (
            f"{row['pass_rate']:.4f} [{row['pass_interval'][0]:.4f}, {row['pass_interval'][1]:.4f}] "
            f"[{row['pass_bootstrap'][0]:.4f}, {row['pass_bootstrap'][1]:.4f}] "
            f"({row['pass_events']} of {row['unsafe']}, {row['pass_environments']} environments)"
        )  # fmt: skip
        cells = [row["split"], row["origins"], str(row["seed"]), f"{row['n']:,}", f"{row['unsafe']:,}"]
        cells += [_delta_text(e) for e in row["paper"]] + [_delta_text(e) for e in row["conditional"]]
        lines.append("| " + " | ".join(cells + [mae, rate]) + " |")
    notes = (
        f"Model {result['onnx']} (deployed delta {result['delta']:.4f} m); beta = {result['beta']:g}; "
        f"states within {result['radius']} m of their origin; largest MuJoCo - exact scan difference "
        f"{result['scan_max_abs_difference']:.2e} m over {result['scan_origins']} origins; "
        f"{result['wall_s']:.0f} s wall time. n/a: N too small for (eps, beta). Rates carry 95 % "
        f"intervals: Wilson's (points as independent) and over {result['bootstrap_reps']} resamples "
        f"of the split's whole environments."
    )
    return "\n".join(lines) + "\n\n" + notes + "\n"


def _plain(value: Any) -> Any:
    """A config value as plain Python (lists, dicts, scalars), interpolations resolved."""
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def crosscheck(cfg: DictConfig) -> dict[str, Any]:
    """Runs the check of ``cfg`` (conf/crosscheck.yaml), logs the table, writes it; returns it."""
    start = time.perf_counter()
    for mode in cfg.origins:
        if mode not in ORIGIN_MODES:
            raise ValueError(f"origins must name modes among {ORIGIN_MODES}, got {mode!r}")
    model = ValueFunction.load(cfg.onnx, threads=cfg.threads)
    if model.delta is None or model.spec.calibration is None:
        raise ValueError(f"{cfg.onnx} carries no calibration; export a calibrated model")
    radius = float(model.spec.calibration.calib_radius)
    eps, beta = [float(e) for e in cfg.eps], float(cfg.beta)
    rows, scan_worst = [], 0.0
    for split in cfg.splits:
        manifest, environments = read_split(Path(cfg.grids) / split)
        sampler = SplitSampler(environments, manifest, model)
        indices = np.array([env.index for env in environments])
        if radius > sampler.robot_radius:
            raise ValueError(
                f"calibration radius {radius} m exceeds the robot radius {sampler.robot_radius} m: states "
                f"could hide behind obstacles, and this check makes no visibility test"
            )
        scan_rng = np.random.default_rng([zlib.crc32(split.encode()), 7])
        scan_worst = max(scan_worst, scan_agreement(sampler, scan_rng, cfg.scan_origins, cfg.ego_radius))
        for mode in cfg.origins:
            for seed in cfg.seeds:
                rng = np.random.default_rng([int(seed), zlib.crc32(split.encode()), ORIGIN_MODES.index(mode)])
                share = float(cfg.near_fraction) if mode == "near_mix" else 0.0
                points = sampler.sample(
                    rng, cfg.num_points, share, cfg.near_distance, cfg.ego_radius, radius, cfg.chunk_points
                )
                row = {"split": split, "origins": mode, "seed": int(seed)}
                row |= summarize(points, eps, beta, model.delta, indices, cfg.bootstrap_reps)
                rows.append(row)
                log.info(
                    "%s %s seed %d: N %d, unsafe %d, paper delta %s m, conditional delta %s m, "
                    "near-boundary MAE %s m, unsafe passing %s of %d",
                    split, mode, seed, row["n"], row["unsafe"],
                    " / ".join(_delta_text(e) for e in row["paper"]),
                    " / ".join(_delta_text(e) for e in row["conditional"]),
                    "n/a" if row["near_boundary_mae"] is None else f"{row['near_boundary_mae']:.3f}",
                    row["pass_events"], row["unsafe"],
                )  # fmt: skip
    result = {
        "onnx": str(cfg.onnx), "delta": model.delta, "beta": beta, "eps": eps, "radius": radius,
        "bootstrap_reps": cfg.bootstrap_reps, "scan_max_abs_difference": scan_worst,
        "scan_origins": cfg.scan_origins * len(cfg.splits),
        "config": {k: _plain(v) for k, v in cfg.items() if k != "paths"}, "rows": rows,
        "wall_s": time.perf_counter() - start,
    }  # fmt: skip
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "crosscheck.json").write_text(json.dumps(result, indent=2) + "\n")
    table = markdown(result)
    (out / "crosscheck.md").write_text(table)
    print(table)
    return result


@hydra.main(version_base="1.3", config_path="../../conf", config_name="crosscheck")
def main(cfg: DictConfig) -> None:
    crosscheck(cfg)


if __name__ == "__main__":
    main()
