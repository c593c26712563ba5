"""Robot-side runtime (numpy and onnxruntime only): value-network wrapper, estimator, filter."""
