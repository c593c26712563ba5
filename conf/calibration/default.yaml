# Theorem 1 of the paper; sized for a laptop CPU (experiment=paper: N = 10^7).
checkpoint: ${paths.model}/best.ckpt
grids: ${paths.grids}
output_dir: ${paths.artifacts}/calibration
num_points: 200000            # N
beta: 1.0e-12                 # confidence 1 - beta
eps: [1.0e-1, 1.0e-2, 1.0e-3] # violation rates to tabulate
deployed_eps: 1.0e-2          # the delta that the filter uses (paper 1e-2)
calib_radius: 0.1             # m: states this close to the scan's origin, as the filter queries
origins_per_environment: 10
states_per_origin: 100
chunk_points: 65536           # inputs scored at a time
score: paper                  # the deployed statistic: paper | clipped | joint | conditional (SPEC 7)
clip: 1.0                     # m, c of the clipped statistic
distribution: uniform_free    # uniform_free (origins anywhere free) | near_obstacles (clearance < near_distance)
near_distance: 1.0            # m
holdout_points: 100000        # independent points for the empirical check of each guarantee
