"""The benchmark's settings as one typed, frozen value (like ``data.settings.GenerationSpec``).

``BenchmarkSpec.from_config`` reads the ``benchmark`` node of ``conf/sim.yaml`` (the ``conf/sim``
group) and ``filter`` (the QP's objective and speed limit); every name is checked against its
registry, so a typo fails before any episode runs, with the available names.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from ocr_vn.runtime.filter import OBJECTIVES, SpeedLimit
from ocr_vn.utils import check_integer, file_sha256
from sim.abs_baseline.runtime import POLICY_FILE, REACH_AVOID_FILE
from sim.benchmark.conditions import DIFFICULTIES, Condition, scene_family
from sim.filter_settings import FilterSettings
from sim.filters import FILTERS, filter_kind
from sim.planners import PLANNERS
from sim.robots import POLICIES
from sim.types import EpisodeSpec

# bumped when a trial's row changes meaning (2: the paper's q_bar and NVE, oracle with the estimator;
# 3: overspeed, the speed limit among the stored settings; 4: excess_speed; 5: the filter settings,
# the robot profiles and the CBF's lead)
ROW_FORMAT = 5
CODE_KEY = "code"  # the stored settings' entry that records the code version, not compared on resume
ENGINES = ("lockstep", "serial")


@dataclass(frozen=True)
class BenchmarkSpec:
    """One benchmark: which scenes, controllers and filters, and where the results go.

    Attributes:
        onnx: the exported model (read when a filter needs it).
        output_dir: the benchmark's folder (trials, trajectories, report).
        oracle_dir: where the oracle's exact grids are kept. A grid's file is named by the problem it
            solves (``sim.filters.grids``) and no model enters it, so benchmarks of any folder and any
            model share one: a rerun after retraining solves none. None: ``<output_dir>/oracle``.
        family: the scene family (``sim.benchmark.conditions.FAMILIES``): Table III's scenes, or
            another family's.
        difficulties: names of the family's variants (Table III's: its ``DIFFICULTIES``).
        planners, policies, filters: names of their registries.
        trials: scenes per difficulty; each runs every controller and filter.
        first_trial: the first scene's index per difficulty (scenes first_trial, ...,
            first_trial + trials - 1): a held-out run takes scenes that no choice was made on. Like
            the shards, not among the settings a folder stores (a folder may hold both ranges).
        timeout: s per episode.
        seed: the scenes' seed.
        workers: joblib processes.
        deltas: levels (m) to run the delta-taking filters at (``ocr``, ``ocr_no_de``), one
            episode each; None: the calibrated level only.
        objective: the filter QP's choice among safe twists (``filter.objective``, one of
            ``ocr_vn.runtime.filter.OBJECTIVES``).
        speed_limit: caps the forward speed of the interventions by the nominal's
            (``filter.speed_limit``, ``ocr_vn.runtime.SpeedLimit``); None: the whole box.
        filter_settings: the rest of ``filter``: the QP's weights, tie-break and slack weight,
            the stall detector, the lead, the oracle's margin and lattice, the CBF's
            (``sim.filter_settings.FilterSettings``).
        saved_scenes: per difficulty, the first scenes whose trajectories are saved (for figures).
        engine: ``lockstep`` (the episodes of ``lockstep_scenes`` scenes advance together,
            ``sim.benchmark.lockstep``) or ``serial`` (one episode after another); both give the
            same trials, bit for bit, so the engine is not among the settings a folder stores.
        lockstep_scenes: scenes per lockstep batch (each worker runs one batch at a time).
        abs_dir: the trained ABS baseline's folder (``sim.abs_baseline``), read where the planners
            include ``ABS`` or the filters ``abs``; None: none.
        shard, shards: this job runs every ``shards``-th scene from scene ``shard`` on (the jobs of
            a Hydra multirun ``benchmark.shards=N benchmark.shard=0,...,N-1``, on any launcher,
            share one folder); a job of several shards writes its scenes only, and the multirun's
            end (``sim.benchmark.merge``) or a plain run over the folder reports them together.
            Like the engine, not among the settings a folder stores.
    """

    onnx: str
    output_dir: str
    oracle_dir: str | None = None
    family: str = "table_iii"
    difficulties: tuple[str, ...] = tuple(DIFFICULTIES)
    planners: tuple[str, ...] = ("PS", "NVE", "HMN")
    policies: tuple[str, ...] = ("agile", "smooth")
    filters: tuple[str, ...] = ("none", "ocr", "ocr_no_de", "ocr_no_cal", "oracle", "oracle_fixed", "cbf")
    trials: int = 8
    first_trial: int = 0
    timeout: float = 60.0
    seed: int = 0
    workers: int = 2
    deltas: tuple[float, ...] | None = None
    objective: str = "paper"
    speed_limit: SpeedLimit | None = None
    filter_settings: FilterSettings = FilterSettings()
    saved_scenes: int = 1
    engine: str = "lockstep"
    lockstep_scenes: int = 8
    shard: int = 0
    shards: int = 1
    abs_dir: str | None = None

    def __post_init__(self) -> None:
        for name, registry in (
            ("difficulties", scene_family(self.family).variants),
            ("planners", PLANNERS),
            ("policies", POLICIES),
            ("filters", FILTERS),
        ):
            values = tuple(getattr(self, name))
            unknown = [v for v in values if v not in registry]
            if unknown or not values:
                raise ValueError(
                    f"benchmark.{name}: {unknown or values} not found; available: {sorted(registry)}"
                )
            object.__setattr__(self, name, values)
        if self.objective not in OBJECTIVES:
            raise ValueError(f"filter.objective {self.objective!r} not found; available: {OBJECTIVES}")
        check_integer("benchmark.trials", self.trials)
        check_integer("benchmark.first_trial", self.first_trial, least=0)
        check_integer("benchmark.workers", self.workers)
        check_integer("benchmark.saved_scenes", self.saved_scenes, least=0)
        check_integer("benchmark.lockstep_scenes", self.lockstep_scenes)
        check_integer("benchmark.shards", self.shards)
        if check_integer("benchmark.shard", self.shard, least=0) >= self.shards:
            raise ValueError(
                f"benchmark.shard must be in [0, {self.shards - 1}] (shards {self.shards}), got {self.shard}"
            )
        if self.engine not in ENGINES:
            raise ValueError(f"benchmark.engine {self.engine!r} not found; available: {ENGINES}")
        if not self.timeout > 0:
            raise ValueError(f"benchmark.timeout must be a positive time in s, got {self.timeout}")
        if self.deltas is not None:
            deltas = tuple(float(d) for d in self.deltas)
            if not deltas or not all(math.isfinite(d) for d in deltas):
                raise ValueError(
                    f"benchmark.deltas must be finite levels in m (or null), got {list(self.deltas)}"
                )
            object.__setattr__(self, "deltas", deltas)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> BenchmarkSpec:
        """The spec of a ``sim.yaml`` config (its ``benchmark`` node and ``filter``)."""
        node = cfg["benchmark"]
        values = dict(OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node)
        node = cfg["filter"]
        return cls(
            **values, objective=str(node["objective"]), speed_limit=speed_limit_of(node),
            filter_settings=FilterSettings.from_config(node),
        )  # fmt: skip

    @property
    def oracle_folder(self) -> Path:
        """The folder of the oracle's grids (``oracle_dir``, or ``<output_dir>/oracle``)."""
        return Path(self.output_dir) / "oracle" if self.oracle_dir is None else Path(self.oracle_dir)

    @property
    def needs_model(self) -> bool:
        """Whether any filter reads the exported model."""
        return any(filter_kind(name).needs_model for name in self.filters)

    def stored(self) -> dict[str, Any]:
        """What the trials of one output folder must agree on (JSON-ready): the settings that change
        a trajectory, each policy's robot profile as this code has it (box and lead) and the model's
        sha256 (None where no filter reads it, or no file is there), so a model retrained into the
        same path is not mixed with the old one's trials. The code version (``CODE_KEY``) is
        recorded beside them and not compared: a resume after a commit that changes no setting
        keeps its trials."""
        values = asdict(self)
        model = Path(self.onnx)
        keys = ("seed", "timeout", "planners", "policies", "filters", "onnx", "deltas", "objective")
        lead = self.filter_settings.lead
        # folders of Table III's scenes were written before the families and store none
        family = {} if self.family == "table_iii" else {"family": self.family}
        return {
            "row_format": ROW_FORMAT,
            **family,
            **{k: list(v) if isinstance(v, tuple) else v for k, v in values.items() if k in keys},
            "speed_limit": values["speed_limit"],
            "filter_settings": self.filter_settings.stored(
                motion=any(filter_kind(name).reads_motion for name in self.filters),
                cone=any(filter_kind(name).reads_cone for name in self.filters),
                reach_avoid=any(filter_kind(name).reads_abs for name in self.filters),
            ),
            "profiles": {
                name: {
                    "box": None if kind.box is None else {"v": list(kind.box.v), "w": list(kind.box.w)},
                    "lead": kind.lead if lead is None else lead,
                }
                for name, kind in ((p, POLICIES[p]) for p in self.policies)
            },
            "model_sha256": file_sha256(model) if self.needs_model and model.is_file() else None,
            **({"abs_sha256": self.abs_checksums()} if self.uses_abs else {}),
            CODE_KEY: code_version(),
        }

    @property
    def uses_abs(self) -> bool:
        """Whether a planner or a filter reads the ABS folder."""
        return "ABS" in self.planners or any(filter_kind(name).reads_abs for name in self.filters)

    def abs_checksums(self) -> dict[str, str | None]:
        """The sha256 of the ABS folder's two networks (None where absent), so a retrained
        baseline is not mixed with the old one's trials."""
        folder = Path(self.abs_dir) if self.abs_dir is not None else None
        return {
            name: file_sha256(folder / name) if folder is not None and (folder / name).is_file() else None
            for name in (POLICY_FILE, REACH_AVOID_FILE)
        }

    def scenes(self) -> list[tuple[str, int]]:
        """This job's scenes, (difficulty, trial): its shard of every difficulty's scenes
        ``first_trial``, ..., ``first_trial + trials - 1``."""
        indices = range(self.first_trial, self.first_trial + self.trials)
        every = [(difficulty, trial) for difficulty in self.difficulties for trial in indices]
        return every[self.shard :: self.shards]

    def episodes(self, condition: Condition, trial: int) -> Iterator[EpisodeSpec]:
        """Every episode of one scene: controller x filter (x delta, for the filters that take one)."""
        for planner in self.planners:
            for policy in self.policies:
                for name in self.filters:
                    deltas = (
                        self.deltas if self.deltas is not None and filter_kind(name).takes_delta else (None,)
                    )
                    for delta in deltas:
                        yield EpisodeSpec(
                            **condition.episode_fields(), planner=planner, policy=policy, filter=name,
                            timeout=self.timeout, seed=trial, objective=self.objective, delta=delta,
                            speed_limit=self.speed_limit, filter_settings=self.filter_settings,
                            abs_dir=self.abs_dir,
                        )  # fmt: skip


def speed_limit_of(node: Mapping[str, Any]) -> SpeedLimit | None:
    """The ``SpeedLimit`` of a config's ``filter`` node (its ``speed_limit``: enabled, share and
    floor), its keys checked; None where it is absent, null or not enabled."""
    values = node.get("speed_limit")
    if values is None:
        return None
    values = dict(OmegaConf.to_container(values) if OmegaConf.is_config(values) else values)
    unknown = sorted(set(values) - {"enabled", "share", "floor"})
    if unknown:
        raise ValueError(f"filter.speed_limit: unknown keys {unknown}; expected enabled, share and floor")
    enabled = values.pop("enabled", True)
    if not isinstance(enabled, bool):
        raise ValueError(f"filter.speed_limit.enabled must be true or false, got {enabled!r}")
    return SpeedLimit(**values) if enabled else None


def code_version() -> dict[str, Any]:
    """The package's version and, in a git checkout, its commit and whether tracked files had
    changes (None where git or the checkout is absent)."""
    import importlib.metadata
    import shutil
    import subprocess

    try:
        version = importlib.metadata.version("ocr-filter")
    except importlib.metadata.PackageNotFoundError:
        version = None
    root, executable = Path(__file__).resolve().parents[2], shutil.which("git")

    def git(*args: str) -> str | None:
        if executable is None:
            return None
        # an absolute executable, no cwd and inherited descriptors: spawned, never forked from a
        # process whose JAX threads a fork would copy
        done = subprocess.run(
            [executable, "-C", str(root), *args], capture_output=True, text=True, close_fds=False, timeout=10
        )
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    changes = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"version": version, "commit": commit, "modified": None if changes is None else bool(changes)}
