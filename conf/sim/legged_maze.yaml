# @package benchmark
# conf/sim/maze.yaml's scenes on the walking Go1 (conf/sim/legged.yaml's robot): python -m sim.benchmark sim=legged_maze.
defaults:
  - maze
  - _self_

output_dir: ${paths.trained}/sim_legged_maze
policies: [go1]
trials: 48         # scenes per variant: 48 trials a cell
filters: [none, cbf, ocr, ocr_no_cal, ocr_cone_no_cal]
