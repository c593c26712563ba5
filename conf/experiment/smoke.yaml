# @package _global_
# Tiny sizes for tests and quick checks: every stage finishes in well under a minute.
# One file sets the sizes of every stage; each stage reads only its own keys.
grid:
  shape: [21, 21, 12]
solver:
  accuracy: low
num_train: 4
num_val: 2
num_calib: 3
num_test: 2
data:
  environments_per_batch: 2
  origins_per_environment: 3
  states_per_origin: 20
  train_batches_per_epoch: 2
  num_workers: 0
model:
  net:
    width: 32
    depth: 2
  compile: false           # compiling a 2 x 32 network costs more than it saves
trainer:
  max_epochs: 1
  log_every_n_steps: 1     # steps between logged training metrics: an epoch here has only 2
validate_untrained: false
calibration:
  num_points: 5000
  eps: [1.0e-1, 1.0e-2]
  deployed_eps: 1.0e-1
  test_points_per_environment: 200
  bootstrap_reps: 200
benchmark:
  difficulties: [hard]
  planners: [NVE]
  policies: [agile]
  filters: [none, ocr, cbf]
  trials: 2
  timeout: 8.0
  workers: 1
abs:
  envs: 2
  subprocesses: false
  timesteps: 256
  timeout: 4.0
  ppo:
    n_steps: 64
    batch_size: 64
    n_epochs: 1
    net: [16, 16]
  reach_avoid:
    episodes: 4
    validation: 2
    epochs: 1
    width: 16
    depth: 1
