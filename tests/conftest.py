import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    """One Taichi runtime for the whole suite (re-initialising would drop every field)."""
    from solver import backend
    backend.ensure("cpu", "f32")
    yield
