# The OCR value network and its trainer (SPEC section 6). The laptop default is a smaller SIREN
# with a larger learning rate; experiment=paper sets 4 x 512 and 1e-5.
_target_: ocr_vn.module.OCRVNModule
net:
  _target_: ocr_vn.siren.OCRValueNetwork
  width: 256
  depth: 3
  omega_0: 30.0
  value_scale: 1.0   # m
  # V = the scan's clearance minus a learned non-negative deficit (ocr_vn/siren.py); false: the paper's plain SIREN
  clearance_prior: false
  segment_gap: 0.5   # m, consecutive LiDAR hits farther apart are not joined
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4
grad_weight: 1.0
boundary_weight: 0.0   # extra loss weight near V = 0 (0: the paper's plain mean)
boundary_width: 0.3    # m
scheduler: constant    # constant (paper) | cosine (linear warm-up, then cosine decay)
warmup_steps: 0
grad_method: explicit  # or autograd (double backward); see bench/bench_train.py
