# Where every stage reads and writes its artifacts (docs/concepts.md); relative paths are taken
# from the directory the command runs in.
artifacts: artifacts
grids: ${paths.artifacts}/grids
model: ${paths.artifacts}/model
# this run's own directory (logs, checkpoints), made by Hydra
output_dir: ${hydra:runtime.output_dir}
