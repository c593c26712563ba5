# @package benchmark
# The walking Go1 (sim.robots.go1: model, trot) under every planner: python -m sim.benchmark sim=legged.
# A legged episode costs about 2x a disc one (compiled trot), so this is its own, smaller table (README);
# it runs on the default lockstep engine, 1.41x the serial one here (README, "Episodes in lockstep").
defaults:
  - default
  - _self_

output_dir: ${paths.artifacts}/sim_legged
policies: [go1, go1_slow]   # two trots of one controller (sim.robots.go1.trot: TROT, SLOW_TROT), on their state estimate
filters: [none, ocr, ocr_no_de, ocr_no_cal, oracle, cbf]
trials: 4          # scenes per difficulty
