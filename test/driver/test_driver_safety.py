"""The safety monitor: each condition, its level and its action (assembler_ros.driver.safety)."""

import numpy as np

from assembler_ros.can.protocol import (
    ActuatorState,
    Fault,
    FeedbackFrame,
    LoadCellFrame,
    StatusFrame,
)
from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.measurements import Measurements
from assembler_ros.driver.safety import (
    TRACKING,
    TRANSITIONS,
    Action,
    Execution,
    Level,
    Mode,
    monitor,
)

CFG = DriverConfig()  # 100 Hz: data older than 30 ms is stale
NOW = 10.0


def healthy(state=ActuatorState.ENABLED, now=NOW):
    m = Measurements()
    for g in range(8):
        m.update(FeedbackFrame(g, np.full(3, 0.48), 1.0), now - 0.005)
        m.update(LoadCellFrame(g, np.full(3, 50.0), 1.0), now - 0.005)
    for g in range(3):
        m.update(StatusFrame(g, (state,) * 8, (Fault.NONE,) * 8, 1.0), now - 0.05)
    return m


def check(m, mode=Mode.HOLD, bus=(), tx=(0, ""), execution=None):
    return monitor(m, NOW, CFG, 0.1, mode, list(bus), tx[0], tx[1], execution)


def test_healthy_legs_raise_nothing():
    assert check(healthy()) == []
    assert check(healthy(ActuatorState.DISABLED), Mode.DISABLED) == []


def test_stale_feedback_load_cells_and_status_hold_with_error():
    m = healthy()
    m.received["feedback"][3:6] = NOW - 0.031
    m.received["load_cell"][21:] = -np.inf
    m.received["status"][:] = NOW - 0.31
    texts = {c.text: c for c in check(m)}
    assert {c.action for c in texts.values()} == {Action.HOLD} and {
        c.level for c in texts.values()
    } == {Level.ERROR}
    assert "feedback of sp0_leg3, sp0_leg4, sp0_leg5 is 31 ms old (limit 30 ms)" in texts
    assert "no load-cell data received from sp3_leg3, sp3_leg4, sp3_leg5" in texts
    assert any(
        t.startswith("actuator status of sp0_leg0") and "(limit 300 ms)" in t for t in texts
    )


def test_overload_quick_stops_only_while_enabled():
    m = healthy()
    m.forces[4] = -900.0
    [c] = check(m)
    assert c.action is Action.QUICK_STOP and c.level is Level.ERROR
    assert (
        c.text == "load cell of sp0_leg4 reads -900.0 N, beyond the limit +-889.644 N: quick stop"
    )
    [c] = check(m, Mode.DISABLED)
    assert c.action is Action.NONE and c.level is Level.ERROR


def test_actuator_states_measured_lengths_bus_and_tx():
    m = healthy()
    m.states[8:16] = ActuatorState.FAULT
    m.faults[8:16] = Fault.OVERCURRENT
    m.positions[0] = 0.3
    conds = check(m, bus=["bus-off"], tx=(3, "Failed to transmit: No buffer space available"))
    texts = [c.text for c in conds]
    assert (
        "actuators sp1_leg2, sp1_leg3, sp1_leg4, sp1_leg5, sp2_leg0, sp2_leg1, sp2_leg2, sp2_leg3 "
        "are fault (overcurrent), expected enabled" in texts
    )
    assert "measured length of sp0_leg0 0.300000 m is outside [0.38044, 0.580434] m" in texts
    assert "CAN controller error: bus-off" in texts
    assert texts[:2] == [
        "CAN controller error: bus-off",  # the bus first: it also starves the feedback
        "CAN transmit failed in 3 consecutive cycles "
        "(Failed to transmit: No buffer space available)",
    ]
    assert all(c.action is Action.HOLD for c in conds)
    [warn] = check(healthy(), tx=(2, "x"))
    assert warn.level is Level.WARN and warn.action is Action.NONE
    disabled = healthy(ActuatorState.FAULT)
    assert all(c.level is Level.WARN for c in check(disabled, Mode.DISABLED))


def test_execution_path_tolerance_and_timeout():
    m = healthy()
    on_path = Execution(elapsed=1.0, duration=2.0, setpoints=np.full(24, 0.482))
    assert check(m, Mode.EXECUTING, execution=on_path) == []
    off = Execution(1.0, 2.0, np.where(np.arange(24) == 17, 0.4851, 0.48))
    [c] = check(m, Mode.EXECUTING, execution=off)
    assert c.action is Action.HOLD and c.text.startswith(
        "path tolerance: sp2_leg5 is 5.10 mm from its setpoint"
    )
    late = Execution(elapsed=2.71, duration=2.0, setpoints=np.full(24, 0.48))
    [c] = check(m, Mode.EXECUTING, execution=late)
    assert c.text.startswith("execution timeout") and "1.1 x duration + 0.5 s = 2.70 s" in c.text
    assert check(m, Mode.EXECUTING, execution=Execution(2.69, 2.0, np.full(24, 0.48))) == []


def test_quick_stop_conditions_come_first():
    m = healthy()
    m.received["feedback"][:] = NOW - 1.0
    m.forces[0] = 1000.0
    assert check(m)[0].action is Action.QUICK_STOP


def test_a_leg_lagging_behind_its_recent_setpoints_is_on_the_path():
    """The path error was |measured - last setpoint|: feedback up to 3 cycles old at 0.025 m/s ate
    0.75 mm of the tolerance (a re-plan was aborted at 5.02 mm with ~3.3 mm of normal lag). Now
    the error is the distance to the range of the last 3 sets; a leg off that range still trips."""
    m = healthy()
    m.positions[:] = 0.48
    step = CFG.velocity_max * CFG.period  # 0.25 mm a cycle
    recent = 0.48 + step * np.arange(2, 5)[:, None] * np.ones(
        24
    )  # the leg 2 cycles behind the oldest
    tight = CFG.replace(path_tolerance=0.0003)
    moving = Execution(1.0, 2.0, recent)
    assert [
        c
        for c in monitor(m, NOW, tight, 0.1, Mode.EXECUTING, [], 0, "", moving)
        if c.text.startswith("path")
    ][0].text.startswith("path tolerance: sp0_leg0 is 0.50 mm")
    m.positions[:] = 0.48 + 2 * step  # at the oldest recent set: lagging, on the path
    assert monitor(m, NOW, tight, 0.1, Mode.EXECUTING, [], 0, "", moving) == []
    last_only = Execution(1.0, 2.0, recent[-1])  # the old reference flags the same lag
    assert monitor(m, NOW, tight, 0.1, Mode.EXECUTING, [], 0, "", last_only) != []


def test_the_transition_table_keeps_the_state_machine_safe():
    assert set(TRANSITIONS) == set(Mode) and all(m not in to for m, to in TRANSITIONS.items())
    enabled = set(TRACKING) | {Mode.ENABLING}
    # a disable is always possible, and an overload quick-stops every enabled mode
    assert all(Mode.DISABLED in TRANSITIONS[m] for m in set(Mode) - {Mode.DISABLED})
    assert all(Mode.QUICK_STOPPED in TRANSITIONS[m] for m in enabled)
    # the actuators track setpoints only after all 24 confirm an enable
    unpowered = set(Mode) - set(TRACKING)
    assert {m for m in unpowered if TRANSITIONS[m] & set(TRACKING)} == {Mode.ENABLING}
    assert all(TRANSITIONS[m] & set(TRACKING) <= {Mode.HOLD} for m in unpowered)
    # an execution starts only from HOLD; a stop brakes only a motion
    assert {m for m in Mode if Mode.EXECUTING in TRANSITIONS[m]} == {Mode.HOLD}
    assert {m for m in Mode if Mode.STOPPING in TRANSITIONS[m]} == {Mode.EXECUTING}
    # whatever happened, an enable re-arms (or, disabled, starts the way to it)
    assert all(
        Mode.ENABLING in TRANSITIONS[m] for m in set(Mode) - {Mode.ENABLING, Mode.EXECUTING}
    )
