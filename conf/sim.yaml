# python -m sim.benchmark: trials over difficulty x controller x filter (paper Table III, V, VI).
# The paper's 100 trials per cell by default (benchmark.trials=40: 40 per cell).
defaults:
  - paths: default
  - sim: default          # conf/sim/default.yaml, placed at benchmark.* (sim.benchmark.spec.BenchmarkSpec)
  - filter: default       # conf/filter/default.yaml: the QP's objective and speed limit
  - hydra: default
  - _self_
  - experiment: null

task_name: sim
hydra:
  callbacks:
    merge_shards:         # a multirun's shards (benchmark.shard, benchmark.shards) reported as one table
      _target_: sim.benchmark.merge.MergeShards
