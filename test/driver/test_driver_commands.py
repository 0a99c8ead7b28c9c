"""The HostCommand in flight: resent until confirmed (assembler_ros.driver.commands)."""

import concurrent.futures

import pytest

from assembler_ros.can.legs import NUM_LEGS, leg_name
from assembler_ros.can.protocol import STATUS_LEGS, ActuatorState, Command, Fault, StatusFrame
from assembler_ros.driver.commands import HostCommands
from assembler_ros.driver.measurements import Measurements
from assembler_ros.driver.request_queue import RequestQueue, Result

PERIOD = 0.1  # s, the status period
TIMEOUT = 0.3  # s, command_timeout


def report(m: Measurements, now: float, states, fault=Fault.NONE) -> Measurements:
    """Every actuator reports ``states`` (one, or one per leg) in status frames received at
    ``now``."""
    states = list(states) if isinstance(states, (list, tuple)) else [states] * NUM_LEGS
    for g in range(NUM_LEGS // STATUS_LEGS):
        legs = slice(g * STATUS_LEGS, (g + 1) * STATUS_LEGS)
        m.update(StatusFrame(g, tuple(states[legs]), (fault,) * STATUS_LEGS, 0.0), now)
    return m


@pytest.fixture
def commands():
    return HostCommands(RequestQueue(), PERIOD)


def sent(commands, m, times):
    """The commands sent at each of ``times`` (None: nothing)."""
    return [commands.to_send(m, t) for t in times]


def test_nothing_is_sent_until_a_command_is_issued(commands):
    assert sent(commands, Measurements(), [0.0, 1.0]) == [None, None]


@pytest.mark.parametrize("command", list(Command))
def test_a_command_is_resent_once_every_status_period(commands, command):
    commands.issue(command)
    times = [0.0, 0.5 * PERIOD, PERIOD, 1.5 * PERIOD, 2 * PERIOD]
    assert sent(commands, Measurements(), times) == [command, None, command, None, command]


def test_disable_is_confirmed_only_by_every_actuator_disabled_since_its_first_send(commands):
    m = report(Measurements(), 0.0, ActuatorState.DISABLED)  # before the command: no answer to it
    commands.issue(Command.DISABLE)
    assert sent(commands, m, [1.0, 1.2]) == [Command.DISABLE, Command.DISABLE]
    one_left = [ActuatorState.DISABLED] * (NUM_LEGS - 1) + [ActuatorState.QUICK_STOP]
    assert commands.to_send(report(m, 1.3, one_left), 1.4) is Command.DISABLE
    report(m, 1.5, ActuatorState.DISABLED)
    assert sent(commands, m, [1.6, 1.8, 5.0]) == [None, None, None]  # done: never sent again


def test_quick_stop_is_confirmed_once_no_actuator_is_enabled(commands):
    m = Measurements()
    commands.issue(Command.QUICK_STOP)
    assert commands.to_send(m, 1.0) is Command.QUICK_STOP
    one_enabled = [ActuatorState.QUICK_STOP] * (NUM_LEGS - 1) + [ActuatorState.ENABLED]
    assert commands.to_send(report(m, 1.1, one_enabled), 1.2) is Command.QUICK_STOP
    mixed = [ActuatorState.QUICK_STOP, ActuatorState.DISABLED, ActuatorState.FAULT] * 8
    assert commands.to_send(report(m, 1.3, mixed), 1.4) is None


def test_a_new_command_replaces_the_one_in_flight_and_goes_out_at_once(commands):
    m = Measurements()
    commands.issue(Command.ENABLE)
    assert commands.to_send(m, 1.0) is Command.ENABLE
    commands.issue(Command.QUICK_STOP)
    assert sent(commands, m, [1.01, 1.02]) == [Command.QUICK_STOP, None]


def test_enable_succeeds_when_all_24_confirm_and_is_then_done(commands):
    m = Measurements()
    commands.enable(concurrent.futures.Future())
    assert commands.enable_outcome(m, 1.0, TIMEOUT) is None  # not sent yet: no clock running
    assert commands.to_send(m, 1.0) is Command.ENABLE
    report(m, 1.1, ActuatorState.ENABLED)
    assert commands.to_send(m, 1.2) is Command.ENABLE  # ENABLE is not confirmed by sending alone
    outcome = commands.enable_outcome(m, 1.25, TIMEOUT)
    assert outcome.ok and "all 24 actuators confirm" in outcome.message
    assert commands.to_send(m, 1.4) is None and commands.enable_outcome(m, 1.4, TIMEOUT) is None


def test_enable_not_confirmed_in_time_fails_naming_the_legs_that_did_not(commands):
    m = report(Measurements(), 0.5, ActuatorState.ENABLED)  # before the command: no answer to it
    commands.enable(concurrent.futures.Future())
    commands.to_send(m, 1.0)
    states = [ActuatorState.ENABLED] * NUM_LEGS
    states[5] = states[9] = ActuatorState.FAULT
    report(m, 1.1, states, Fault.HEARTBEAT_TIMEOUT)
    assert commands.enable_outcome(m, 1.0 + 0.99 * TIMEOUT, TIMEOUT) is None  # not timed out yet
    outcome = commands.enable_outcome(m, 1.01 + TIMEOUT, TIMEOUT)
    assert not outcome.ok and f"within {TIMEOUT} s" in outcome.message
    assert f"{leg_name(5)}, {leg_name(9)} (fault (heartbeat_timeout))" in outcome.message


def test_only_enable_has_an_outcome(commands):
    commands.issue(Command.DISABLE)
    m = Measurements()
    commands.to_send(m, 1.0)
    report(m, 1.05, ActuatorState.ENABLED)
    assert commands.enable_outcome(m, 1.0 + 2 * TIMEOUT, TIMEOUT) is None


def test_the_waiting_enable_request_is_answered_once_through_the_queue():
    requests = RequestQueue()
    commands = HostCommands(requests, PERIOD)
    waiter = concurrent.futures.Future()
    commands.enable(waiter)
    m = Measurements()
    commands.to_send(m, 1.0)
    outcome = commands.enable_outcome(report(m, 1.05, ActuatorState.ENABLED), 1.1, TIMEOUT)
    commands.answer_enable(outcome)
    assert not waiter.done()  # delivered with the cycle's other answers
    requests.deliver()
    assert waiter.result(0) is outcome
    commands.answer_enable(Result(False, "too late"))  # nobody waits any more: nothing to answer
    requests.deliver()
    assert waiter.result(0) is outcome
