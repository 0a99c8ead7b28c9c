"""The driver's view of the legs (assembler_ros.driver.measurements)."""

import numpy as np

from assembler_ros.can.protocol import ActuatorState, Fault, FeedbackFrame, LoadCellFrame, StatusFrame
from assembler_ros.driver.measurements import Measurements


def test_feedback_updates_positions_velocity_and_ages():
    m = Measurements()
    assert np.all(np.isinf(m.ages("feedback", 5.0)))
    m.update(FeedbackFrame(2, np.array([0.48, 0.49, 0.50]), timestamp=100.00), now=5.0)
    assert m.velocities[6] == 0.0  # no previous sample yet
    m.update(FeedbackFrame(2, np.array([0.4801, 0.49, 0.4999]), timestamp=100.01), now=5.01)
    np.testing.assert_allclose(m.velocities[6:9], [0.01, 0.0, -0.01])
    np.testing.assert_allclose(m.positions[6:9], [0.4801, 0.49, 0.4999])
    assert m.ages("feedback", 5.02)[6] == np.float64(5.02) - 5.01 and np.isinf(m.ages("feedback", 5.02)[0])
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
    assert m.describe_leg_state(7) == "quick_stop (heartbeat_timeout)" and m.describe_leg_state(0) == "enabled"
    assert not m.all_in_state(ActuatorState.ENABLED, since=0.0)
    for g in range(3):
        m.update(StatusFrame(g, (ActuatorState.ENABLED,) * 8, (Fault.NONE,) * 8, 1.0), now=4.0)
    assert m.all_in_state(ActuatorState.ENABLED, since=3.5) and not m.all_in_state(ActuatorState.ENABLED, since=4.0)
