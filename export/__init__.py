"""Export stage: the calibrated value network as one self-checked ONNX file (SPEC section 8)."""
