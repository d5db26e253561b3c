"""Fixtures of the servo tests: a hand-built ONNX 'dark-lumen' segmenter in a model folder."""

import pytest

from tests.helpers.models import toy_onnx


@pytest.fixture
def dark_model_dir(tmp_path):
    """An export folder (model.onnx + manifest.json) with the dark-lumen segmenter, 64x64, T=3."""
    toy_onnx(channel="grey", threshold=0.12, k=60.0, dark=True, folder=tmp_path / "model")
    return tmp_path / "model"
