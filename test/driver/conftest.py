"""Every test here may start a control thread or open a python-can bus: each one is
leak-checked (python-can's autouse model), not only those that ask."""

import pytest
from driver_rig import Rig


@pytest.fixture(autouse=True)
def _no_leaks(leak_check):
    yield


@pytest.fixture
def rig(config, wait_until):
    """make(**params) -> a Rig (driver_rig.Rig), every one closed after the test."""
    rigs = []

    def make(**params):
        rigs.append(Rig(config, wait_until, **params))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()
