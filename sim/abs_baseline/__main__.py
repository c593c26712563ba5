"""``python -m sim.abs_baseline``: trains the ABS baseline into ``abs.output_dir`` (``.train``).

python -m sim.abs_baseline                      # the default: 30 minutes on 2 cores
python -m sim.abs_baseline experiment=smoke     # seconds: the tests' size
"""

from __future__ import annotations

import json

import hydra
from omegaconf import DictConfig, OmegaConf

from sim.abs_baseline.train import run


@hydra.main(version_base="1.3", config_path="../../conf", config_name="abs")
def main(cfg: DictConfig) -> None:
    summary = run(OmegaConf.to_container(cfg.abs, resolve=True))
    print(json.dumps(summary, indent=2))
    print(f"ABS models: {cfg.abs.output_dir}")


if __name__ == "__main__":
    main()
