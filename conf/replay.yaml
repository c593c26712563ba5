# python -m sim.benchmark.replay: videos (and MCAP logs) of one benchmark cell's worst trials, rerun exactly.
defaults:
  - paths: default
  - sim: default          # the benchmark whose trials are replayed (conf/sim/default.yaml)
  - filter: default       # as the benchmark ran (conf/filter/default.yaml)
  - hydra: default
  - _self_
  - experiment: null

task_name: replay
replay:
  planner: NVE
  policy: agile
  filter: ocr
  delta: null      # m: the level of a delta sweep's cell; null: any
  worst: 3
  camera: follow   # follow | arena
  log: false       # also an MCAP log per trial (pip install -e '.[log]')
