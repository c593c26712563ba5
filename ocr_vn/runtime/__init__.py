"""Robot-side runtime (numpy and onnxruntime only): value-network wrapper, estimator, filter."""

from ocr_vn.runtime.value_function import MetadataError, ValueFunction

__all__ = ["MetadataError", "ValueFunction"]
