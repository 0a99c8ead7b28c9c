"""Fixtures of the CAN protocol tests."""

import pytest

from assembler_ros.can.protocol import load_protocol


@pytest.fixture(scope="module")
def proto():
    """The protocol of the packaged config/assembler_can.dbc."""
    return load_protocol()
