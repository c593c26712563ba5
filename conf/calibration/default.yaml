# Theorem 1 of the paper; sized for a laptop CPU (experiment=paper: N = 10^7).
checkpoint: ${paths.model}/best.ckpt
grids: ${paths.grids}
output_dir: ${paths.calibration}
# N independent points of the calib split: each picks its environment uniformly, its own origin
# (calibration.distribution), the scan at that origin and one state within calib_radius of it
num_points: 400000            # N
beta: 1.0e-12                 # confidence 1 - beta
eps: [1.0e-1, 1.0e-2, 1.0e-3] # violation rates to tabulate
deployed_eps: 1.0e-2          # the delta that the filter uses (paper 1e-2)
calib_radius: 0.1             # m: states this close to the scan's origin, as the filter queries
chunk_points: 65536           # inputs scored at a time
score: conditional            # the deployed statistic: paper | clipped | joint | conditional (docs/calibration.md)
clip: 1.0                     # m, c of the clipped statistic
distribution: uniform_free    # uniform_free (origins anywhere free) | near_obstacles (clearance < near_distance)
near_distance: 1.0            # m
# the check of every guarantee on the test split (environments no other stage reads)
test_points_per_environment: 500
# the uncertainty that comes from the environments: resample whole environments
bootstrap_reps: 1000
bootstrap_seed: 0
delta_coverage: 0.9           # of the bootstrap interval of each delta (test rates: 95 %)
