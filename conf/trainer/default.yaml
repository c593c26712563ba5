_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
max_epochs: 28
# a new stream of training pairs every epoch (the datamodule seeds it with the epoch)
reload_dataloaders_every_n_epochs: 1
# the gradient term is supervised in validation too
inference_mode: false
log_every_n_steps: 10
num_sanity_val_steps: 1
