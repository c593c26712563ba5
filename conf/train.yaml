# python train.py: fit the OCR value network on the grid store (docs/data.md, docs/training.md).
# Sweeps: python train.py -m seed=0,1,2: each job trains, calibrates and exports into <artifacts>/runs/<its overrides>
# (seed-1, ...), and the sweep ends with a table of its jobs (sweep.md in its directory).
defaults:
  - paths: default
  - data: default
  - model: siren
  - trainer: default
  - logger: wandb
  - callbacks: default
  - calibration: default  # read by a multirun's jobs, which calibrate and export after training
  - export: default
  - hydra: default
  - _self_
  - experiment: null

task_name: train
hydra:
  callbacks:
    sweep_table:          # a multirun's jobs as one table (ocr_vn.sweep.SweepTable)
      _target_: ocr_vn.sweep.SweepTable
  job:
    config:
      override_dirname:   # a job's folder name under <artifacts>/runs: seed-1, model.net.width-128+seed-0
        kv_sep: "-"
        item_sep: "+"
        exclude_keys: [paths.artifacts, paths.grids, paths.trained, logger, hydra/launcher, validate_untrained]
seed: 0
# a checkpoint to resume an interrupted run from (its last.ckpt, say)
ckpt_path: null
# score the untrained network on the validation set first, to show what training bought
validate_untrained: true
