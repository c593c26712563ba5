# Weights & Biases, offline by default: no account and no network; the run's files land in the
# run directory. `logger.offline=false` syncs (after `wandb login`).
_target_: lightning.pytorch.loggers.WandbLogger
save_dir: ${paths.output_dir}
project: ocr-filter
name: null
offline: true
log_model: false
