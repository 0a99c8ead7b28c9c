"""Fixtures of the whole-package tests (the console scripts and their exact output)."""

import pytest


@pytest.fixture
def no_stray_output(capsys):
    """For a test that checks its exact stderr: collect garbage first, so an earlier test's
    rclpy task that died at node shutdown does not print 'exception was never retrieved' (its
    finaliser's line) into this one's output."""
    import gc

    gc.collect()
    capsys.readouterr()
