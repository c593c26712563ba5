# Where every stage reads and writes its artifacts (docs/concepts.md); relative paths are taken
# from the directory the command runs in.
artifacts: artifacts
grids: ${paths.artifacts}/grids
# one trained model's folders; each job of a training multirun has its own, <artifacts>/runs/<overrides>
trained: ${paths.artifacts}
model: ${paths.trained}/model
calibration: ${paths.trained}/calibration
export: ${paths.trained}/export
# this run's own directory (logs, checkpoints), made by Hydra
output_dir: ${hydra:runtime.output_dir}
