"""Export of trained models to ONNX model folders (model.onnx + manifest.json), with parity checks
against PyTorch and optional INT8/FP16 variants."""
