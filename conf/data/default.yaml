# Training pairs streamed from the grid store (docs/data.md); the laptop-sized batch.
_target_: data.datamodule.GridPairDataModule
grids: ${paths.grids}
environments_per_batch: 10   # E (paper 10)
origins_per_environment: 10  # O (paper 10)
states_per_origin: 100       # S (paper 500)
ego_radius: 4.0              # m
rel_radius: 1.0              # m
lidar:
  num_rays: 100
  min_range: 0.2             # m
  max_range: 10.0            # m
  mounting_offset: [0.0, 0.0]  # m, body frame
train_batches_per_epoch: 200
val_environments: null       # all of them
num_workers: 1
cache_size: 64
seed: ${seed}
val_seed: 1234
max_tries: 50
near_fraction: 0.5           # share of origins with clearance below near_distance (paper 0)
near_distance: 1.0           # m
