# @package benchmark
# Paper Fig. 5: ABS-Agile's safety over a grid of payloads and frictions (sim.benchmark.conditions, family
# dynamics: Table III's medium scenes at each cell's payload and friction) with no filter, ABS, OCR and
# OCR\DE (docs/abs.md): python -m sim.benchmark sim=abs_grid.
defaults:
  - default
  - _self_

output_dir: ${paths.trained}/sim_abs_grid
family: dynamics
difficulties: [payload-1.0_friction0.50, payload-1.0_friction0.75, payload-1.0_friction1.00, payload-1.0_friction1.25, payload-1.0_friction1.50, payload-0.5_friction0.50, payload-0.5_friction0.75, payload-0.5_friction1.00, payload-0.5_friction1.25, payload-0.5_friction1.50, payload+0.0_friction0.50, payload+0.0_friction0.75, payload+0.0_friction1.00, payload+0.0_friction1.25, payload+0.0_friction1.50, payload+0.5_friction0.50, payload+0.5_friction0.75, payload+0.5_friction1.00, payload+0.5_friction1.25, payload+0.5_friction1.50, payload+1.0_friction0.50, payload+1.0_friction0.75, payload+1.0_friction1.00, payload+1.0_friction1.25, payload+1.0_friction1.50]  # every cell of GRID_PAYLOADS x GRID_FRICTIONS
planners: [ABS]
policies: [agile]
filters: [none, abs, ocr, ocr_no_de]
trials: 40         # scenes per cell: 1,000 scenes a filter, as the paper's figure
saved_scenes: 0
