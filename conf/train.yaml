# python train.py: fit the OCR value network on the grid store (docs/data.md, docs/training.md).
# Sweeps: python train.py -m model.net.width=128,256 'paths.model=${paths.output_dir}/model' (each run, and its model, in its own directory).
defaults:
  - paths: default
  - data: default
  - model: siren
  - trainer: default
  - logger: wandb
  - callbacks: default
  - hydra: default
  - _self_
  - experiment: null

task_name: train
seed: 0
# a checkpoint to resume an interrupted run from (its last.ckpt, say)
ckpt_path: null
# score the untrained network on the validation set first, to show what training bought
validate_untrained: true
