# @package benchmark
# Moving obstacles on the disc (sim.benchmark.conditions, family moving): people who cross the path,
# come towards the robot or wander, and a box dropped in front of it: python -m sim.benchmark sim=moving.
# The oracle is left out: its exact value is solved for standing obstacles (docs/decisions/moving-obstacles.md).
defaults:
  - default
  - _self_

output_dir: ${paths.trained}/sim_moving
family: moving
difficulties: [people, boxdrop]   # the family's variants
planners: [PS, NVE]               # the goal seekers
policies: [agile, smooth]
filters: [none, cbf, ocr, ocr_speed_bound, ocr_speed_scan]
trials: 100        # scenes per variant: 100 trials a cell
