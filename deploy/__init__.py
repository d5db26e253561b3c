"""Torch-free runtime: frame preprocessing (the one input contract), ONNX session, lumen centre."""
