# python -m data.generate: random environments and their HJ value grids (docs/data.md).
# Sharded: python -m data.generate -m hydra/launcher=joblib shard=0,1 num_shards=2
defaults:
  - paths: default
  - grid: default
  - dynamics: default
  - environments: default
  - solver: default
  - hydra: default
  - _self_
  - experiment: null

task_name: generate
seed: 0
# environments per split, each read by one stage: train (fitting), val (model selection),
# calib (calibration), test (the held-out check of the calibration, read by nothing else)
num_train: 300
num_val: 50
num_calib: 400
num_test: 200
# this process solves indices shard, shard + num_shards, ... of each split
shard: 0
num_shards: 1
