# @package benchmark
# The maze of walls and circles, normal and with a slippery patch (paper Table IV; sim.benchmark.conditions,
# family maze) on the disc: python -m sim.benchmark sim=maze. The oracle is left out: its exact value is
# solved for circles, and the maze has walls (docs/decisions/indoor-settings.md).
defaults:
  - default
  - _self_

output_dir: ${paths.trained}/sim_maze
family: maze
difficulties: [normal, slippery]
planners: [PS, NVE]
policies: [agile]
filters: [none, cbf, ocr, ocr_no_de, ocr_no_cal, ocr_cone, ocr_cone_no_cal]
trials: 100        # scenes per variant: 100 trials a cell
timeout: 40.0      # s: the goal is 10 m away
