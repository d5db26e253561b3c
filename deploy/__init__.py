"""Torch-free runtime: frame preprocessing (the one input contract), ONNX session, lumen centre.

``deploy.LumenDetector`` and ``deploy.Detection`` are imported lazily, so that importing
``deploy.preprocess`` (as training does) does not load onnxruntime.
"""

from __future__ import annotations

__all__ = ["Detection", "LumenDetector"]


def __getattr__(name: str):
    if name in __all__:
        from deploy import detector

        return getattr(detector, name)
    raise AttributeError(f"module 'deploy' has no attribute {name!r}")
