checkpoint: ${paths.model}/best.ckpt
calibration: ${paths.calibration}/calibration.json
grids: ${paths.grids}
output: ${paths.export}/ocr_vn.onnx
# without a calibration file, export only when asked, and mark the file uncalibrated
allow_uncalibrated: false
opset: 17
check_points: 512        # random and validation inputs each, for the self-checks
tolerances:
  value: 1.0e-4          # m, ONNX Runtime versus torch
  grad: 1.0e-3           # ONNX Runtime versus torch
  finite_difference: 2.0e-2  # min over the forward, backward and central differences of |fd - grad| / (1 + |grad|)
  step: 2.0e-4           # finite-difference step on x_r (m, m, rad): small, as the distance to the
                         # scan polyline curves like 1 / distance next to it (clearance prior)
