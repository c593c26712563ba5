# python -m sim.apps.crosscheck: the calibration levels of an exported model on independent points
# that sim/ draws with its own code (MuJoCo scans, its own grid interpolation; docs/calibration.md).
defaults:
  - paths: default
  - hydra: default
  - _self_
  - experiment: null

task_name: crosscheck
onnx: ${paths.export}/ocr_vn.onnx   # the exported, calibrated model
grids: ${paths.grids}                         # the grid store: <grids>/<split>/env_NNNNNN.npz
output_dir: ${paths.artifacts}/crosscheck
splits: [calib, test]
origins: [uniform, near_mix]  # uniform: free space; near_mix: near_fraction of them in the band 0 < l < near_distance
num_points: 100000            # per split, origin mode and seed
seeds: [0, 1]
near_fraction: 0.5            # conf/data's training mix
near_distance: 1.0            # m
ego_radius: 4.0               # m: origins have |px|, |py| < ego_radius (docs/data.md)
eps: [1.0e-1, 1.0e-2, 1.0e-3]
beta: 1.0e-12
scan_origins: 20              # per split: MuJoCo scan against the exact renderer
threads: 1                    # ONNX Runtime intra-op threads
chunk_points: 65536           # points the model scores at a time
bootstrap_reps: 1000          # resamples of whole environments for the pass rate's interval
