"""``python -m sim.benchmark``: the paper's Table III in MuJoCo (``sim.benchmark.runner``), resumable.

python -m sim.benchmark                      # make sim: the disc table
python -m sim.benchmark sim=legged           # the Go1's table
python -m sim.benchmark -m hydra/launcher=joblib benchmark.shards=2 benchmark.shard=0,1  # merged at the end
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from sim.benchmark.runner import benchmark


@hydra.main(version_base="1.3", config_path="../../conf", config_name="sim")
def main(cfg: DictConfig) -> None:
    benchmark(cfg)


if __name__ == "__main__":
    main()
