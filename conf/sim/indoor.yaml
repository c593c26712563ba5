# @package benchmark
# Two sharp turns, a dead end and narrow corridors with doorways (paper Fig. 7, section VII-B5;
# sim.benchmark.conditions, family indoor) on the disc: python -m sim.benchmark sim=indoor.
defaults:
  - maze
  - _self_

output_dir: ${paths.trained}/sim_indoor
family: indoor
difficulties: [turns, deadend, corridor]
