# The OCR value network and its trainer (docs/training.md). The laptop default is a smaller SIREN
# that reads the scan's clearance (V = clearance - learned deficit), weights the loss near V = 0
# and decays a larger learning rate; experiment=paper sets the paper's 4 x 512 plain SIREN, 1e-5.
# docs/training.md and docs/decisions/clearance-prior.md measure each of these choices.
_target_: ocr_vn.module.OCRVNModule
net:
  _target_: ocr_vn.siren.OCRValueNetwork
  width: 256
  depth: 3
  omega_0: 30.0
  value_scale: 1.0   # m
  # V = the scan's clearance minus a learned non-negative deficit (ocr_vn/siren.py); false: the paper's plain SIREN
  clearance_prior: true
  segment_gap: 0.5   # m, consecutive LiDAR hits farther apart are not joined
  # s; > 0 scales the deficit by value_scale + deficit_horizon * dbar_xy (the horizon T bounds it by T dbar_xy)
  deficit_horizon: 0.0
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
grad_weight: 1.0
boundary_weight: 4.0   # extra loss weight near V = 0 (0: the paper's plain mean)
boundary_width: 0.3    # m
overestimate_weight: 0.0  # extra weight of the value error where V_psi > V (0: symmetric, the paper)
scheduler: cosine      # constant (paper) | cosine (linear warm-up, then cosine decay)
warmup_steps: 200
grad_method: explicit  # or autograd (double backward); see bench/bench_train.py
# auto: bf16 where the CPU (AMX / AVX512-BF16) or GPU has bf16 units, else "32" (bf16 emulated on
# an AVX2 CPU is far slower than float32; docs/decisions/precision.md); bf16: the hidden layers
# under bfloat16 autocast (first layer, prior, loss float32)
precision: auto
compile: true          # torch.compile the training and validation passes (explicit gradient only)
