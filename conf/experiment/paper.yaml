# @package _global_
# The paper's sizes (meant for a GPU): 1,000 + 100 environments on (100, 100, 60) at very_high
# (plus 1,000 to calibrate on and 500 to test the calibration on).
# One file sets the sizes of every stage; each stage reads only its own keys.
grid:
  shape: [100, 100, 60]
solver:
  accuracy: very_high
num_train: 1000
num_val: 100
num_calib: 1000
num_test: 500
data:
  states_per_origin: 500   # 10 x 10 x 500 = 50,000 pairs per batch
  train_batches_per_epoch: 500
  num_workers: 4
  near_fraction: 0.0       # origins uniform in free space
model:
  net:
    width: 512
    depth: 4
    clearance_prior: false # the paper's plain SIREN
  optimizer:
    lr: 1.0e-5
  boundary_weight: 0.0     # the plain mean of eq. (value + gradient) errors
  overestimate_weight: 0.0 # symmetric
  scheduler: constant
  warmup_steps: 0
  precision: "32"          # float32 eager, as the paper trained
  compile: false
trainer:
  max_epochs: 200
calibration:
  num_points: 10000000
benchmark:
  trials: 100
abs:                       # the ABS baseline at a cluster node's size (the paper's ran in Isaac Gym: docs/abs.md)
  envs: 32
  timesteps: 5000000
  reach_avoid:
    episodes: 20000
