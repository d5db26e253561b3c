"""Fixtures shared by every test package; the plain functions live in tests/helpers/ (test modules
import them from there: ``from tests.helpers.config import compose``)."""

from __future__ import annotations

import inspect

import pytest

from tests.helpers.config import compose
from tests.helpers.models import toy_onnx


@pytest.fixture(name="compose")
def compose_fixture():
    """:func:`compose` as a fixture."""
    return compose


@pytest.fixture(name="toy_onnx")
def toy_onnx_fixture():
    """:func:`toy_onnx` as a fixture (the one toy-ONNX builder of the tests)."""
    return toy_onnx


def pytest_collection_modifyitems(config, items):
    """Mark ``cli`` every test whose own code starts a subprocess (``make test-fast`` skips them;
    test modules that run a command's main in-process set ``pytestmark = pytest.mark.cli``)."""
    for item in items:
        fn = getattr(item, "function", None)
        try:
            src = inspect.getsource(fn) if fn is not None else ""
        except (OSError, TypeError):
            src = ""
        if "subprocess." in src or "Popen(" in src:
            item.add_marker(pytest.mark.cli)
