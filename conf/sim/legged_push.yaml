# @package benchmark
# conf/sim/push.yaml's scenes on the walking Go1 (conf/sim/legged.yaml's robot): python -m sim.benchmark sim=legged_push.
defaults:
  - push
  - _self_

output_dir: ${paths.trained}/sim_legged_push
policies: [go1]
trials: 48         # scenes per variant: 48 trials a cell
filters: [none, cbf, ocr, ocr_no_cal]
