"""Every test here may start a control thread or open a python-can bus: each one is
leak-checked (python-can's autouse model), not only those that ask."""

import uuid

import pytest


@pytest.fixture(autouse=True)
def _no_leaks(leak_check):
    yield


@pytest.fixture
def channel():
    """A fresh ipc bus channel name: no test hears another's frames."""
    return f"sim-{uuid.uuid4().hex[:8]}"
