"""Fixtures for the train tests: a tiny toy dataset and a composed, tiny training config."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.config import compose
from tests.helpers.data import make_toy_dataset

TINY = [
    "data.image_size=32", "model.filters=[4,8]", "data.workers=0", "train.batch_size=4",
    "train.progress=false", "threads=1", "name=t",
]


def compose_train(*overrides: str):
    """configs/train.yaml composed with ``overrides`` (tests.conftest.compose)."""
    return compose("train", *overrides)


@pytest.fixture(name="compose_train")
def compose_train_fixture():
    """The :func:`compose_train` helper as a fixture."""
    return compose_train


@pytest.fixture(scope="session")
def toy_root(tmp_path_factory) -> Path:
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "ds", n_cases=6, n_frames=8,
                            size=(32, 32), seed=0)


@pytest.fixture()
def make_cfg(toy_root, tmp_path):
    """make_cfg(*overrides) -> a tiny config on the toy dataset with runs under tmp_path."""
    def make(*overrides: str, runs: Path | None = None):
        return compose_train(f"data.root={toy_root}", f"runs_dir={runs or tmp_path / 'runs'}",
                             *TINY, *overrides)
    return make
