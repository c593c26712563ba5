# @package benchmark
# The benchmark's settings (sim.benchmark.spec.BenchmarkSpec); experiment files override benchmark.*.
onnx: ${paths.export}/ocr_vn.onnx
output_dir: ${paths.trained}/sim  # beside its model: paths.trained=<artifacts>/runs/seed-1 benchmarks that run's
oracle_dir: ${paths.artifacts}/oracle  # the oracle's exact grids, named by problem: every benchmark shares them
difficulties: [easy, medium, hard]
planners: [PS, NVE, HMN]
policies: [agile, smooth]
filters: [none, ocr, ocr_no_de, ocr_no_cal, oracle, oracle_fixed, cbf]
trials: 100        # scenes per difficulty (each runs every controller and filter), the paper's 100 a cell
first_trial: 0     # the first scene's index: first_trial=68 trials=34 runs scenes 68-101, held out from choices made on 0-67
timeout: 60.0      # s
seed: 0
workers: 2         # joblib processes, one per core
deltas: null       # [m, ...]: run ocr and ocr_no_de at each level (one exported file); null: calibrated
saved_scenes: 1    # per difficulty, the first scenes whose trajectories are saved for the figures
engine: lockstep   # lockstep: a batch's episodes advance together (the same trials as serial, bit for bit)
lockstep_scenes: 8 # scenes per lockstep batch, one batch per worker at a time
abs_dir: ${paths.artifacts}/abs  # the trained ABS baseline (python -m sim.abs_baseline), read by planner ABS and filter abs
shard: 0           # this job's scenes: every shards-th from scene `shard` (a multirun over shard=0,...,N-1)
shards: 1
