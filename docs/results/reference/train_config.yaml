paths:
  artifacts: artifacts
  grids: artifacts/grids
  model: artifacts/model
  output_dir: /work/main/outputs/train/2026-12-23_20-20-15
data:
  _target_: data.datamodule.GridPairDataModule
  grids: artifacts/grids
  environments_per_batch: 10
  origins_per_environment: 10
  states_per_origin: 100
  ego_radius: 4.0
  rel_radius: 1.0
  lidar:
    num_rays: 100
    min_range: 0.2
    max_range: 10.0
    mounting_offset:
    - 0.0
    - 0.0
  train_batches_per_epoch: 200
  val_environments: null
  num_workers: 1
  cache_size: 64
  seed: 0
  val_seed: 1234
  max_tries: 50
  near_fraction: 0.5
  near_distance: 1.0
model:
  _target_: ocr_vn.module.OCRVNModule
  net:
    _target_: ocr_vn.siren.OCRValueNetwork
    width: 256
    depth: 3
    omega_0: 30.0
    value_scale: 1.0
    clearance_prior: true
    segment_gap: 0.5
    deficit_horizon: 0.0
  optimizer:
    _target_: torch.optim.Adam
    _partial_: true
    lr: 0.0002
  grad_weight: 1.0
  boundary_weight: 4.0
  boundary_width: 0.3
  overestimate_weight: 0.0
  scheduler: cosine
  warmup_steps: 200
  grad_method: explicit
  precision: auto
  compile: true
trainer:
  _target_: lightning.pytorch.Trainer
  default_root_dir: /work/main/outputs/train/2026-12-23_20-20-15
  accelerator: auto
  devices: 1
  max_epochs: 28
  reload_dataloaders_every_n_epochs: 1
  inference_mode: false
  log_every_n_steps: 10
  num_sanity_val_steps: 1
logger:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: /work/main/outputs/train/2026-12-23_20-20-15
  project: ocr-filter
  name: null
  offline: true
  log_model: false
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: /work/main/outputs/train/2026-12-23_20-20-15/checkpoints
    filename: epoch_{epoch:03d}
    monitor: val/loss
    mode: min
    save_last: true
    auto_insert_metric_name: false
  progress_bar:
    _target_: lightning.pytorch.callbacks.TQDMProgressBar
    refresh_rate: 5
task_name: train
seed: 0
ckpt_path: null
validate_untrained: true
