"""The driver's view of the legs (assembler_ros.driver.measurements)."""

import numpy as np

from assembler_ros.can.protocol import (
    ActuatorState,
    Fault,
    FeedbackFrame,
    LoadCellFrame,
    StatusFrame,
)
from assembler_ros.driver.measurements import Measurements


def test_feedback_updates_positions_velocity_and_ages():
    m = Measurements()
    assert np.all(np.isinf(m.ages("feedback", 5.0)))
    m.update(FeedbackFrame(2, np.array([0.48, 0.49, 0.50]), timestamp=100.00), now=5.0)
    assert m.velocities[6] == 0.0  # no previous sample yet
    m.update(FeedbackFrame(2, np.array([0.4801, 0.49, 0.4999]), timestamp=100.01), now=5.01)
    np.testing.assert_allclose(m.velocities[6:9], [0.01, 0.0, -0.01])
    np.testing.assert_allclose(m.positions[6:9], [0.4801, 0.49, 0.4999])
    assert m.ages("feedback", 5.02)[6] == np.float64(5.02) - 5.01 and np.isinf(
        m.ages("feedback", 5.02)[0]
    )
    assert m.stamps["feedback"][7] == 100.01


def test_load_cells_and_status():
    m = Measurements()
    m.update(LoadCellFrame(7, np.array([1.0, 2.0, 3.0]), 1.0), now=2.0)
    assert m.forces[21:].tolist() == [1.0, 2.0, 3.0] and np.isnan(m.forces[0])
    assert m.describe_leg_state(0) == "unknown"
    states = (ActuatorState.ENABLED,) * 7 + (ActuatorState.QUICK_STOP,)
    faults = (Fault.NONE,) * 7 + (Fault.HEARTBEAT_TIMEOUT,)
    for g in range(3):
        m.update(StatusFrame(g, states, faults, 1.0), now=3.0)
    assert (
        m.describe_leg_state(7) == "quick_stop (heartbeat_timeout)"
        and m.describe_leg_state(0) == "enabled"
    )
    assert not m.all_in_state(ActuatorState.ENABLED, since=0.0)
    for g in range(3):
        m.update(StatusFrame(g, (ActuatorState.ENABLED,) * 8, (Fault.NONE,) * 8, 1.0), now=4.0)
    assert m.all_in_state(ActuatorState.ENABLED, since=3.5) and not m.all_in_state(
        ActuatorState.ENABLED, since=4.0
    )


def test_velocity_is_not_fooled_by_two_samples_microseconds_apart():
    """Under load the device can answer two heartbeats back to back: their lengths are 20 us
    apart and 1 um of wire rounding over that read 0.05 m/s for a 0.025 m/s motion."""
    speed = 0.025
    stamps = [k * 0.01 for k in range(12)]
    stamps[4:] = [0.03001, 0.03003] + stamps[5:-1]  # two answers 20 us apart, then on time
    m = Measurements()
    readings = []
    for t in stamps:
        lengths = np.round(0.48 + speed * t * np.ones(3), 6)  # the wire's 1 um
        m.update(FeedbackFrame(0, lengths, timestamp=1.7e9 + t), now=t)
        readings.append(m.velocities[0])
    assert max(abs(v) for v in readings) <= 1.1 * speed
    assert abs(readings[-1] - speed) <= 0.05 * speed


def test_velocity_starts_afresh_after_a_silence():
    m = Measurements()
    m.update(FeedbackFrame(0, np.full(3, 0.48), timestamp=10.0), now=1.0)
    m.update(
        FeedbackFrame(0, np.full(3, 0.49), timestamp=11.0), now=2.0
    )  # 1 s later: no slope from it
    assert m.velocities[0] == 0.0
    m.update(FeedbackFrame(0, np.full(3, 0.4901), timestamp=11.01), now=2.01)
    np.testing.assert_allclose(m.velocities[:3], 0.01)
