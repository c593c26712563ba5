# The OCR value network and its trainer (SPEC section 6). The laptop default is a smaller SIREN
# with a larger learning rate; experiment=paper sets 4 x 512 and 1e-5.
_target_: ocr_vn.module.OCRVNModule
net:
  _target_: ocr_vn.siren.OCRValueNetwork
  width: 256
  depth: 3
  omega_0: 30.0
  value_scale: 1.0   # m
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4
grad_weight: 1.0
grad_method: explicit  # or autograd (double backward); see bench/bench_train.py
