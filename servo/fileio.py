"""Atomic file writes for servo outputs (the implementation lives in deploy.fileio)."""

from deploy.fileio import atomic_path, write_json_atomic, write_text_atomic

__all__ = ["atomic_path", "write_json_atomic", "write_text_atomic"]
