# @package benchmark
# Table III's medium scenes with two lateral pushes, none, light (2-6 N s) and heavy (12-24 N s)
# (paper Fig. 1 f; sim.benchmark.conditions, family push) on the disc: python -m sim.benchmark sim=push.
defaults:
  - default
  - _self_

output_dir: ${paths.trained}/sim_push
family: push
difficulties: [none, light, heavy]
planners: [PS, NVE]
policies: [agile]
filters: [none, cbf, ocr, ocr_no_de, ocr_no_cal, oracle]
trials: 100        # scenes per variant: 100 trials a cell
