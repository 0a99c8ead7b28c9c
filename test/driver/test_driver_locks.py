"""Locked legs, the driver's degraded mode, without a bus (assembler_ros.driver.locks and
where the monitor, the enable confirmation and the curve check use them)."""

import concurrent.futures
import math

import numpy as np
import pytest
from test_driver_commands import report
from test_driver_safety import NOW, healthy

from assembler_ros.can.legs import LEG_NAMES, NUM_LEGS
from assembler_ros.can.protocol import ActuatorState, Command, Fault
from assembler_ros.driver.commands import HostCommands
from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.locks import (
    NO_LOCKS,
    LockError,
    Locks,
    moved,
    parse_request,
    trajectory_violation,
    unlock_refusal,
)
from assembler_ros.driver.measurements import Measurements
from assembler_ros.driver.request_queue import RequestQueue
from assembler_ros.driver.safety import Action, Level, Mode, monitor
from assembler_ros.driver.trajectory import Plan, TrajectoryError, TrajectoryPoint, validate

CFG = DriverConfig()  # goal_tolerance 0.1 mm; stroke 0.38044 .. 0.580434 m
HERE = np.full(NUM_LEGS, 0.48)  # the measured lengths


def parse(names, positions=(), measured=HERE, current=NO_LOCKS):
    return parse_request(names, positions, measured, current, CFG)


def test_a_request_locks_the_named_legs_where_they_stand():
    assert parse(["sp1_leg3"]) == {9: 0.48}
    assert parse(["sp1_leg3", "sp0_leg0"], [math.nan, 0.48005]) == {9: 0.48, 0: 0.48005}
    assert parse([]) == {}  # the empty request: nothing locked
    # an already locked leg keeps its held length for NaN (it is not re-measured)
    held = Locks.of({9: 0.48004})
    assert parse(["sp1_leg3"], [math.nan], current=held) == {9: 0.48004}


@pytest.mark.parametrize(
    "names, positions, message",
    [
        (["sp4_leg0"], [], "unknown joint 'sp4_leg0'"),
        (["leg"], [], "unknown joint 'leg'"),
        (["sp1_leg3", "sp1_leg3"], [], "joint 'sp1_leg3' appears twice in the lock request"),
        (["sp1_leg3"], [0.48, 0.48], "position has 2 values for 1 names"),
        (["sp1_leg3"], [0.6], "lock of sp1_leg3 0.600000 m is outside the stroke [0.38044, "),
        (["sp1_leg3"], [0.3], "lock of sp1_leg3 0.300000 m is outside the stroke"),
        (["sp1_leg3"], [math.inf], "the length of sp1_leg3 is inf, not finite"),
        (
            ["sp1_leg3"],
            [0.4805],
            "lock of sp1_leg3 at 0.480500 m is 0.500 mm from its measured length 0.480000 m "
            "(goal_tolerance 0.1 mm): a leg is locked where it stands",
        ),
    ],
    ids=["unknown", "garbage", "duplicate", "count", "above", "below", "infinite", "elsewhere"],
)
def test_bad_requests_are_refused_with_the_reason(names, positions, message):
    with pytest.raises(LockError) as e:
        parse(names, positions)
    assert message in str(e.value)


def test_a_leg_without_feedback_or_measured_outside_the_stroke_cannot_be_locked():
    measured = HERE.copy()
    measured[2], measured[3] = np.nan, 0.59
    with pytest.raises(LockError, match="no feedback from sp0_leg2"):
        parse(["sp0_leg2"], measured=measured)
    with pytest.raises(LockError, match="measured length of sp0_leg3 0.590000 m is outside"):
        parse(["sp0_leg3"], measured=measured)


def test_locks_are_immutable_sets_with_names_and_a_mask():
    locks = Locks.of({9: 0.48, 0: 0.5})
    assert locks.legs == (0, 9) and locks.names == ["sp0_leg0", "sp1_leg3"] and len(locks) == 2
    assert np.flatnonzero(locks.mask).tolist() == [0, 9]
    assert locks.describe() == "sp0_leg0 at 0.500000 m, sp1_leg3 at 0.480000 m"
    assert not NO_LOCKS and NO_LOCKS.describe() == "none"
    assert locks.stamp > 0


def test_a_trajectory_that_moves_a_locked_leg_is_named():
    locks = Locks.of({9: 0.48})
    rows = np.tile(HERE, (3, 1))
    assert trajectory_violation(rows, locks, 1e-4, lambda k: f"point {k}") is None
    rows[2, 9] = 0.49
    assert trajectory_violation(rows, locks, 1e-4, lambda k: f"point {k}") == (
        "point 2: the locked leg sp1_leg3 is at 0.490000 m, 10.000 mm from its held length "
        "0.480000 m (goal_tolerance 0.1 mm): plan with it held"
    )
    assert trajectory_violation(rows, NO_LOCKS, 1e-4, str) is None


def test_the_curve_between_the_points_must_keep_a_locked_leg_held():
    """Knots on the held length, but a velocity at the middle one swings the cubic away."""
    start = HERE.tolist()
    v = [0.0] * NUM_LEGS
    swing = list(v)
    swing[9] = 0.02
    points = [
        TrajectoryPoint(0.0, start, v),
        TrajectoryPoint(1.0, start, swing),
        TrajectoryPoint(2.0, start, v),
    ]
    plan = Plan(validate(LEG_NAMES, points, CFG), HERE)
    plan.check(CFG)  # no locks: a valid curve
    with pytest.raises(TrajectoryError, match=r"interpolated at t = .* the locked leg sp1_leg3"):
        plan.check(CFG, Locks.of({9: 0.48}))
    plan.check(CFG, Locks.of({8: 0.48}))  # another leg stays


def test_unlocking_needs_the_leg_enabled_and_tracking():
    enabled = int(ActuatorState.ENABLED)
    assert unlock_refusal(9, enabled, 0.48, 0.48005, CFG) is None
    assert "no setpoint is held (enable first)" in unlock_refusal(9, enabled, 0.48, None, CFG)
    assert "it reports fault, not enabled" in unlock_refusal(
        9, int(ActuatorState.FAULT), 0.48, 0.48, CFG
    )
    assert "it reports unknown" in unlock_refusal(9, -1, 0.48, 0.48, CFG)
    assert "does not track its setpoint (0.500 mm off" in unlock_refusal(
        9, enabled, 0.48, 0.4805, CFG
    )


def test_moved_names_the_locked_legs_away_from_their_held_length():
    locks = Locks.of({9: 0.48, 10: 0.48})
    measured = HERE.copy()
    measured[10] = 0.4802
    assert [(k, round(e, 7)) for k, e in moved(locks, measured, 1e-4)] == [(10, 0.0002)]


def faulted(legs, fault=Fault.OVERCURRENT):
    m = healthy()
    m.states[legs] = ActuatorState.FAULT
    m.faults[legs] = fault
    return m


def conditions(m, locks, mode=Mode.HOLD):
    return monitor(m, NOW, CFG, 0.1, mode, [], 0, "", None, locks=locks)


def test_a_fault_on_a_locked_leg_is_reported_not_acted_on_one_elsewhere_holds():
    locks = Locks.of({9: 0.48})
    (c,) = conditions(faulted([9]), locks)
    assert (c.level, c.action) == (Level.WARN, Action.NONE)
    assert c.text == (
        "locked actuators sp1_leg3 are fault (overcurrent): "
        "tolerated, held at their locked lengths"
    )
    out = conditions(faulted([9, 3]), locks)
    assert [(c.level, c.action) for c in out] == [
        (Level.ERROR, Action.HOLD),
        (Level.WARN, Action.NONE),
    ]
    assert out[0].text == "actuators sp0_leg3 are fault (overcurrent), expected enabled"
    # unlocked, the same fault holds, as it always did
    (c,) = conditions(faulted([9]), NO_LOCKS)
    assert c.action is Action.HOLD and "sp1_leg3 are fault" in c.text


def test_a_locked_leg_in_another_state_than_fault_still_holds():
    m = healthy()
    m.states[9] = ActuatorState.QUICK_STOP
    (c,) = conditions(m, Locks.of({9: 0.48}))
    assert c.action is Action.HOLD and "sp1_leg3 are quick_stop" in c.text


def test_a_locked_leg_that_moves_stops_the_motion_in_every_mode():
    m = healthy()
    m.positions[9] = 0.48025
    for mode in (Mode.HOLD, Mode.EXECUTING, Mode.DISABLED):
        (c,) = conditions(m, Locks.of({9: 0.48}), mode)
        assert (c.level, c.action) == (Level.ERROR, Action.HOLD)
        assert c.text.startswith(
            "locked leg sp1_leg3 moved: measured 0.480250 m, 0.250 mm from its held length "
            "0.480000 m (goal_tolerance 0.1 mm)"
        )
    assert conditions(m, Locks.of({9: 0.48022})) == []


def test_enable_is_confirmed_with_locked_legs_in_fault():
    commands = HostCommands(RequestQueue(), 0.1)
    commands.enable(concurrent.futures.Future())
    m = Measurements()
    assert commands.to_send(m, 1.0) is Command.ENABLE
    states = [ActuatorState.ENABLED] * NUM_LEGS
    states[9] = ActuatorState.FAULT
    report(m, 1.05, states)
    m.faults[9] = Fault.OVERCURRENT
    locked = np.zeros(NUM_LEGS, dtype=bool)
    unlocked_leg = locked.copy()
    unlocked_leg[3] = True
    assert commands.enable_outcome(m, 1.1, 0.3) is None  # not locked: not confirmed
    assert commands.enable_outcome(m, 1.1, 0.3, unlocked_leg) is None
    locked[9] = True
    outcome = commands.enable_outcome(m, 1.1, 0.3, locked)
    assert outcome.ok and outcome.message == (
        "enabled: 23 actuators confirm, the locked sp1_leg3 report fault (overcurrent) "
        "(tolerated); holding the measured lengths"
    )
