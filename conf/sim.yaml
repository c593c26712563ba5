# python -m sim.benchmark: trials over difficulty x controller x filter (paper Table III, V, VI).
# Sized to finish in about 15 minutes on 2 CPU cores; experiment=paper runs 100 trials per cell.
defaults:
  - paths: default
  - hydra: default
  - _self_
  - experiment: null

task_name: sim
benchmark:
  model: ${paths.artifacts}/export/ocr_vn.onnx
  output_dir: ${paths.artifacts}/sim
  difficulties: [easy, medium, hard]
  planners: [PS, NVE, HMN]
  policies: [agile, smooth]
  filters: [none, ocr, ocr_no_de, ocr_no_cal, oracle, cbf]
  trials: 8          # scenes per difficulty; each runs every controller and filter
  timeout: 60.0      # s
  seed: 0
  workers: 2         # joblib processes, one per core
