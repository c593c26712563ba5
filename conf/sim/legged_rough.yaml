# @package benchmark
# Table III's medium scenes on the walking Go1, on a flat floor and on bumps up to 3 cm (paper Fig. 1 d, i, j;
# sim.benchmark.conditions, family rough): python -m sim.benchmark sim=legged_rough. The disc has no legs for it.
defaults:
  - default
  - _self_

output_dir: ${paths.trained}/sim_legged_rough
family: rough
difficulties: [flat, bumps]
planners: [PS, NVE]
policies: [go1]
filters: [none, cbf, ocr, ocr_no_cal]
trials: 48         # scenes per variant: 48 trials a cell
