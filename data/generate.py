"""``python -m data.generate``: fill the grid store with solved environments (docs/data.md).

Every split of ``data.environments.SPLITS`` (train, val, calib, test) gets ``num_<split>``
environments.

Each environment is a pure function of (seed, split, index), so the work splits into shards
(``shard=i num_shards=n``, indices i, i + n, ...) that never overlap and can run as a Hydra
multirun. A rerun skips every valid file and regenerates missing, partial or corrupt ones; a
store written by a different configuration is refused before any solve.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from data.environments import SPLITS, sample_environment
from data.settings import GenerationSpec
from data.solve import BRTSolver
from data.store import (
    CorruptFileError,
    EnvironmentGrid,
    ensure_manifest,
    environment_filename,
    make_manifest,
    read_environment,
    write_environment,
)

log = logging.getLogger(__name__)
# a sign-change fraction above this over the convergence window flags an environment as unconverged
UNCONVERGED_SIGN_CHANGE = 0.01


@dataclass
class GenerationSummary:
    """What one ``generate`` call did.

    Attributes:
        written: environments solved and written (missing ones plus ``regenerated``).
        skipped: valid files left as they were.
        regenerated: partial or corrupt files that were solved again.
        environment_seconds: wall time (s) to sample, solve and write each environment written;
            the first includes the solve's one JIT compile.
        residual_max_abs_change: per environment of this shard, max |dV| over the window (m).
        residual_sign_change_fraction: per environment, fraction of grid signs that changed.
    """

    written: int = 0
    skipped: int = 0
    regenerated: int = 0
    environment_seconds: list[float] = field(default_factory=list)
    residual_max_abs_change: list[float] = field(default_factory=list)
    residual_sign_change_fraction: list[float] = field(default_factory=list)

    @property
    def seconds_per_environment(self) -> float:
        """Mean s/env over the environments written, the compile excluded when there are several."""
        steady = self.environment_seconds[1:] or self.environment_seconds
        return float(np.mean(steady)) if steady else float("nan")

    def describe(self) -> str:
        """A few lines for the log."""
        timing = (
            f"{self.seconds_per_environment:.2f} s/env (the first, with the JIT compile, "
            f"{self.environment_seconds[0]:.2f} s)"
            if self.written
            else "nothing to solve"
        )
        lines = [
            f"written {self.written} (of which {self.regenerated} replaced corrupt files), "
            f"skipped {self.skipped} valid, {timing}"
        ]
        if self.residual_max_abs_change:
            dv = np.asarray(self.residual_max_abs_change)
            signs = np.asarray(self.residual_sign_change_fraction)
            lines.append(
                f"convergence over the last window: max|dV| median {np.median(dv):.3g} m, "
                f"max {dv.max():.3g} m; "
                f"sign changes median {np.median(signs):.2%}, max {signs.max():.2%}; "
                f"{int(np.sum(signs > UNCONVERGED_SIGN_CHANGE))} of {len(signs)} environments change "
                f"more than {UNCONVERGED_SIGN_CHANGE:.0%} of their signs"
            )
        return "\n".join(lines)


def shard_indices(num_environments: int, shard: int, num_shards: int) -> range:
    """Indices of one shard: shard, shard + num_shards, ... below num_environments."""
    return range(shard, num_environments, num_shards)


def _count(cfg: DictConfig, key: str) -> int:
    value = cfg[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{key} must be a non-negative integer, got {value!r}")
    return value


def _check_sharding(shard: object, num_shards: object) -> None:
    if isinstance(num_shards, bool) or not isinstance(num_shards, int) or num_shards < 1:
        raise ValueError(f"num_shards must be a positive integer, got {num_shards!r}")
    if isinstance(shard, bool) or not isinstance(shard, int) or not 0 <= shard < num_shards:
        raise ValueError(f"shard must be an integer in [0, num_shards={num_shards}), got {shard!r}")


def package_versions() -> dict[str, str]:
    """Versions of the packages that determine the solved values."""
    return {name: version(name) for name in ("hj-reachability", "jax", "jaxlib", "numpy")}


def generate(cfg: DictConfig) -> GenerationSummary:
    """Solves and writes this shard's missing environments of every split.

    Every setting is validated and every manifest checked before the first solve.

    Raises:
        ValueError: a bad setting, named with the value and what was expected.
        data.store.ManifestMismatchError: the store was written by a different configuration.
    """
    spec = GenerationSpec.from_config(cfg)
    counts = {split: _count(cfg, f"num_{split}") for split in SPLITS}
    _check_sharding(cfg.shard, cfg.num_shards)
    root = Path(cfg.paths.grids)
    versions = package_versions()
    for split in SPLITS:
        ensure_manifest(root / split, make_manifest(spec, split, counts[split], versions))

    summary = GenerationSummary()
    todo: list[tuple[str, int, Path]] = []
    for split in SPLITS:
        for index in shard_indices(counts[split], cfg.shard, cfg.num_shards):
            path = root / split / environment_filename(index)
            if not path.exists():
                todo.append((split, index, path))
                continue
            try:
                stored = read_environment(path, shape=spec.grid.shape)
            except CorruptFileError as err:
                log.warning("regenerating %s", err)
                summary.regenerated += 1
                todo.append((split, index, path))
                continue
            summary.skipped += 1
            summary.residual_max_abs_change.append(stored.residual_max_abs_change)
            summary.residual_sign_change_fraction.append(stored.residual_sign_change_fraction)
    log.info(
        "grid store %s, shard %d/%d: %d environments to solve, %d already valid",
        root, cfg.shard, cfg.num_shards, len(todo), summary.skipped,
    )  # fmt: skip

    if todo:
        solver = BRTSolver(spec.grid, spec.controls, spec.solver, spec.environments.robot_radius)
        bar = tqdm(todo, desc=f"solving (shard {cfg.shard}/{cfg.num_shards})", unit="env", dynamic_ncols=True)
        for split, index, path in bar:
            start = time.perf_counter()
            environment = sample_environment(spec.environments, spec.seed, split, index)
            solution = solver.solve(environment)
            grid = EnvironmentGrid(
                index=index,
                obstacles=environment.obstacles,
                disturbance_bound=environment.disturbance_bound,
                value=solution.value,
                residual_max_abs_change=solution.residual_max_abs_change,
                residual_sign_change_fraction=solution.residual_sign_change_fraction,
            )
            write_environment(path, grid)
            summary.environment_seconds.append(time.perf_counter() - start)
            summary.written += 1
            summary.residual_max_abs_change.append(solution.residual_max_abs_change)
            summary.residual_sign_change_fraction.append(solution.residual_sign_change_fraction)
            bar.set_postfix(
                split=split, sign_change=f"{solution.residual_sign_change_fraction:.2%}", refresh=False
            )
    log.info("%s", summary.describe())
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="generate")
def main(cfg: DictConfig) -> None:
    # JAX logs at INFO that it looked for TPUs; that is noise beside the progress bar
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    generate(cfg)


if __name__ == "__main__":
    main()
