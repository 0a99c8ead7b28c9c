"""Fixtures of the node tests."""

import pytest
from ros_harness import RosHarness


@pytest.fixture(scope="module")
def harness():
    """A ROS context, an executor spinning the module's nodes and a probe node; closed after
    the module's last test."""
    h = RosHarness()
    try:
        yield h
    finally:
        h.close()
