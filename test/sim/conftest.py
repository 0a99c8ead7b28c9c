"""Every test here may start a control thread or open a python-can bus: each one is
leak-checked (python-can's autouse model), not only those that ask."""

import pytest


@pytest.fixture(autouse=True)
def _no_leaks(leak_check):
    yield
