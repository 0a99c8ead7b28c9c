"""What the nodes share (assembler_ros.nodes.common): severity logging and throttling."""

import types

import pytest
import rclpy.logging
from diagnostic_msgs.msg import DiagnosticStatus

from assembler_ros.driver.safety import Level
from assembler_ros.nodes import common
from assembler_ros.nodes.common import Throttle, log_at_level


class RecordingLogger:
    def __init__(self):
        self.calls = []

    def __getattr__(self, severity):
        return lambda text: self.calls.append((severity, text))


@pytest.mark.parametrize(
    "level, severity",
    [
        (Level.OK, "info"),
        (Level.WARN, "warning"),
        (Level.ERROR, "error"),
        (DiagnosticStatus.OK, "info"),
        (DiagnosticStatus.WARN, "warning"),
        (DiagnosticStatus.ERROR, "error"),
        (DiagnosticStatus.STALE, "error"),
    ],
)
def test_a_level_is_logged_at_its_severity(level, severity):
    logger = RecordingLogger()
    log_at_level(logger, level, "text")
    assert logger.calls == [(severity, "text")]


def test_one_rclpy_logger_takes_every_severity_in_turn():
    # rclpy raises when one call site logs at a second severity
    logger = rclpy.logging.get_logger("test_node_common")
    for level in (Level.OK, Level.ERROR, DiagnosticStatus.WARN, Level.OK, DiagnosticStatus.STALE):
        log_at_level(logger, level, "severity changes")


@pytest.fixture
def clock(monkeypatch):
    now = types.SimpleNamespace(t=100.0)
    monkeypatch.setattr(common, "time", types.SimpleNamespace(monotonic=lambda: now.t))
    return now


def test_throttle_is_due_first_then_once_per_period(clock):
    throttle = Throttle()
    assert throttle.due(1.0)
    clock.t += 0.75  # binary fractions: the sums are exact
    assert not throttle.due(1.0)
    clock.t += 0.25
    assert throttle.due(1.0)
    assert not throttle.due(1.0)


def test_throttle_is_due_at_once_on_a_new_key_and_counts_the_period_from_it(clock):
    throttle = Throttle()
    assert throttle.due(1.0, ("fk", b"\x00"))
    clock.t += 0.25
    assert not throttle.due(1.0, ("fk", b"\x00"))
    assert throttle.due(1.0, ("fk", b"\x02"))
    clock.t += 0.25
    assert throttle.due(1.0, ("fk", b"\x00"))  # back again: a change too
    clock.t += 0.75
    assert not throttle.due(1.0, ("fk", b"\x00"))
    clock.t += 0.25
    assert throttle.due(1.0, ("fk", b"\x00"))


def test_a_throttle_has_its_own_history(clock):
    a, b = Throttle(), Throttle()
    assert a.due(1.0, 3)
    assert b.due(1.0, 3)
    assert not a.due(1.0, 3)
