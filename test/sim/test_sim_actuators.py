"""Simulated actuators: limited tracking and the device state machine
(assembler_ros.sim.actuators)."""

import numpy as np
import pytest

from assembler_ros.can.protocol import ActuatorState, Command, Fault
from assembler_ros.sim.actuators import ActuatorBank, ActuatorLimits

LIMITS = ActuatorLimits(velocity_max=0.03, acceleration_max=0.5, length_min=0.38, length_max=0.58)
ALL = slice(0, 24)


def enabled_bank(start=0.48):
    bank = ActuatorBank(LIMITS, np.full(24, start))
    bank.command(Command.ENABLE)
    return bank


def run(bank, seconds, dt=0.005):
    trace = [bank.positions.copy()]
    for _ in range(int(round(seconds / dt))):
        bank.advance(dt)
        trace.append(bank.positions.copy())
    return np.array(trace)


def test_tracks_a_step_under_velocity_and_acceleration_limits_and_stops_on_target():
    bank = enabled_bank()
    bank.set_targets(ALL, np.full(24, 0.50))
    dt = 0.005
    trace = run(bank, 1.5, dt)
    v = np.diff(trace[:, 0]) / dt
    assert np.max(np.abs(v)) <= LIMITS.velocity_max + 1e-12
    assert np.max(np.abs(np.diff(v))) / dt <= LIMITS.acceleration_max * 1.01
    assert np.all(trace[:, 0] <= 0.50 + 1e-9)  # no overshoot
    assert bank.positions[0] == pytest.approx(0.50, abs=1e-9) and bank.velocities[0] == 0.0
    assert not bank.moving


def test_disabled_actuators_ignore_setpoints_and_enable_holds_in_place():
    bank = ActuatorBank(LIMITS, np.full(24, 0.48))
    bank.set_targets(ALL, np.full(24, 0.50))
    run(bank, 0.2)
    assert np.all(bank.positions == 0.48)
    bank.command(Command.ENABLE)
    assert np.all(bank.targets == 0.48) and np.all(bank.states == ActuatorState.ENABLED)


def test_setpoint_outside_the_stroke_faults_the_leg_and_holds():
    bank = enabled_bank()
    targets = np.full(24, 0.49)
    targets[4] = 0.60
    bank.set_targets(ALL, targets)
    assert bank.states[4] == ActuatorState.FAULT and bank.faults[4] == Fault.SETPOINT_RANGE
    run(bank, 0.5)
    assert bank.positions[4] == 0.48 and bank.positions[3] == pytest.approx(0.49)
    bank.command(Command.ENABLE)
    assert bank.states[4] == ActuatorState.ENABLED and bank.faults[4] == Fault.NONE


def test_quick_stop_and_heartbeat_loss_brake_at_the_acceleration_limit():
    bank = enabled_bank()
    bank.set_targets(ALL, np.full(24, 0.56))
    run(bank, 0.2)
    v0 = bank.velocities[0]
    assert v0 == pytest.approx(LIMITS.velocity_max)
    bank.command(Command.QUICK_STOP)
    assert np.all(bank.states == ActuatorState.QUICK_STOP)
    p0 = bank.positions[0]
    run(bank, 0.2)
    braking = v0**2 / (2 * LIMITS.acceleration_max)
    assert bank.positions[0] - p0 == pytest.approx(braking, rel=0.05) and not bank.moving
    bank2 = enabled_bank()
    bank2.heartbeat_lost()
    assert np.all(bank2.states == ActuatorState.QUICK_STOP) and np.all(
        bank2.faults == Fault.HEARTBEAT_TIMEOUT
    )


def test_stuck_actuator_does_not_move_and_reports_nothing():
    bank = enabled_bank()
    bank.stuck[2] = True
    bank.set_targets(ALL, np.full(24, 0.50))
    run(bank, 1.2)
    assert bank.positions[2] == 0.48 and bank.states[2] == ActuatorState.ENABLED
    assert bank.positions[3] == pytest.approx(0.50)


def test_a_leg_stuck_with_a_fault_reports_it_through_enable_until_freed():
    bank = enabled_bank()
    bank.set_targets(ALL, np.full(24, 0.50))
    run(bank, 0.3)
    here = bank.positions[2]
    bank.stick([2], fault=Fault.OVERCURRENT)
    assert bank.states[2] == ActuatorState.FAULT and bank.faults[2] == Fault.OVERCURRENT
    assert bank.velocities[2] == 0.0
    run(bank, 1.0)
    assert bank.positions[2] == here and bank.positions[3] == pytest.approx(0.50)
    bank.command(Command.ENABLE)  # still jammed: still faulty
    assert bank.states[2] == ActuatorState.FAULT and bank.faults[2] == Fault.OVERCURRENT
    assert np.all(np.delete(bank.states, 2) == ActuatorState.ENABLED)
    bank.set_targets(ALL, np.full(24, 0.49))
    run(bank, 0.5)
    assert bank.positions[2] == here
    bank.stick([2], False)  # freed: the fault stays latched until an enable
    assert bank.states[2] == ActuatorState.FAULT and bank.stuck_faults[2] == Fault.NONE
    bank.command(Command.ENABLE)
    assert bank.states[2] == ActuatorState.ENABLED and bank.faults[2] == Fault.NONE
    bank.set_targets(ALL, np.full(24, 0.49))
    run(bank, 1.0)
    assert bank.positions[2] == pytest.approx(0.49)


def test_a_disabled_leg_stuck_with_a_fault_reports_it_once_enabled():
    bank = ActuatorBank(LIMITS, np.full(24, 0.48))
    bank.stick(slice(0, 3), fault=Fault.INTERNAL)
    assert np.all(bank.states == ActuatorState.DISABLED) and np.all(bank.stuck[:3])
    bank.command(Command.ENABLE)
    assert np.all(bank.states[:3] == ActuatorState.FAULT)
    assert np.all(bank.faults[:3] == Fault.INTERNAL) and bank.states[3] == ActuatorState.ENABLED


def test_disable_stops_at_once_and_end_stops_hold():
    bank = enabled_bank(start=0.579)
    bank.velocities[:] = 0.03  # moving outward when the host disables
    bank.command(Command.QUICK_STOP)
    run(bank, 0.2)
    assert np.all(bank.positions <= LIMITS.length_max)  # braking ran into the end stop
    bank.command(Command.DISABLE)
    assert np.all(bank.velocities == 0) and np.all(bank.states == ActuatorState.DISABLED)


def test_limits_are_validated():
    with pytest.raises(ValueError, match="velocity_max"):
        ActuatorLimits(0.0, 1.0, 0.3, 0.5)
    with pytest.raises(ValueError, match="length_min < length_max"):
        ActuatorLimits(0.1, 1.0, 0.5, 0.5)
    with pytest.raises(ValueError, match="24 initial lengths"):
        ActuatorBank(LIMITS, np.zeros(5))
