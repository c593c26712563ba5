# @package benchmark
# Moving obstacles on the walking Go1 (conf/sim/moving.yaml's scenes, conf/sim/legged.yaml's robot):
# python -m sim.benchmark sim=legged_moving.
defaults:
  - moving
  - _self_

output_dir: ${paths.trained}/sim_legged_moving
policies: [go1]
trials: 48         # scenes per variant: 48 trials a cell
