# @package benchmark
# The walking Go1 (sim.robots.go1: model, trot) under every planner: python -m sim.benchmark sim=legged.
# A legged episode costs more than a disc one (a trot controller at the physics rate), so this is its
# own, smaller table (docs/go1.md); it runs on the default lockstep engine (docs/benchmark.md).
defaults:
  - default
  - _self_

output_dir: ${paths.trained}/sim_legged
policies: [go1, go1_slow]   # two trots of one controller (sim.robots.go1.trot: TROT, SLOW_TROT), on their state estimate
filters: [none, ocr, ocr_no_de, ocr_no_cal, oracle, cbf]
trials: 4          # scenes per difficulty
