# @package benchmark
# conf/sim/indoor.yaml's scenes on the walking Go1 (conf/sim/legged.yaml's robot): python -m sim.benchmark sim=legged_indoor.
defaults:
  - indoor
  - _self_

output_dir: ${paths.trained}/sim_legged_indoor
policies: [go1]
trials: 48         # scenes per variant: 48 trials a cell
filters: [none, cbf, ocr, ocr_no_cal, ocr_cone, ocr_cone_no_cal]
