# python -m export: the calibrated value network as one self-checked ONNX file (docs/export.md).
defaults:
  - paths: default
  - export: default
  - hydra: default
  - _self_
  - experiment: null

task_name: export
seed: 0
