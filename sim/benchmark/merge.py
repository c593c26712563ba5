"""The Hydra callback that reports the shards of a multirun as one benchmark (``conf/sim.yaml``).

The jobs of ``python -m sim.benchmark -m benchmark.shards=N benchmark.shard=0,...,N-1`` write
their scenes into one folder and report nothing; when the launcher (joblib on one machine,
submitit on a SLURM cluster) has seen every job end, ``MergeShards.on_multirun_end`` aggregates
the folder into the tables a single run would have written.
"""

from __future__ import annotations

from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from sim.benchmark.runner import merge
from sim.benchmark.spec import BenchmarkSpec


class MergeShards(Callback):
    """After a multirun of shards: one report over every scene its jobs wrote. A multirun without
    shards (a sweep over difficulties, models or folders) reports job by job and is left alone."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        settings = BenchmarkSpec.from_config(config)
        if settings.shards > 1:
            merge(settings)
