"""Export stage: the calibrated value network as one self-checked ONNX file (docs/export.md)."""
