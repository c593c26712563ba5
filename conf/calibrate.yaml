# python -m calibration: the conformal calibration level delta of the trained network (docs/calibration.md).
defaults:
  - paths: default
  - calibration: default
  - hydra: default
  - _self_
  - experiment: null

task_name: calibrate
seed: 0
