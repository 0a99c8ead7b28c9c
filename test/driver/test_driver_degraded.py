"""The driver's degraded mode with the simulator, no ROS: locked legs (issue 15, part 3) and
the simulator's stuck leg that makes them needed (part 5).

The sequence the main job runs: a leg sticks (reporting FAULT) during a motion, the driver
stops and holds, the operator locks the leg where it stands, enables again, and executes a
new trajectory that keeps the leg at its held length.
"""

import math

import numpy as np
import pytest

from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.can.protocol import ActuatorState, Fault
from assembler_ros.driver.goals import GoalState
from assembler_ros.driver.safety import Action, Level, Mode
from assembler_ros.driver.trajectory import TrajectoryPoint
from assembler_ros.sim.simulator import SimConfig, StuckLeg

LEG = 9  # sp1_leg3
STICK_AT = 2.0  # s of sim time: the motion below runs from about 0.5 s to 3.7 s


def held_move(start, goal, held, velocity_max, fraction=0.6):
    """(duration, points): a linear move from ``start`` to ``goal`` with LEG at ``held``."""
    start, goal = np.array(start, dtype=float), np.array(goal, dtype=float)
    start[LEG] = goal[LEG] = held
    duration = max(float(np.max(np.abs(goal - start))) / (fraction * velocity_max), 0.1)
    return duration, [
        TrajectoryPoint(0.0, start.tolist()),
        TrajectoryPoint(duration, goal.tolist()),
    ]


def run_to_goal(r, wait_until, points, duration):
    assert r.driver.submit(LEG_NAMES, points).ok, r.snap().last_rejection
    result = r.driver.execute()
    assert result.ok, result.message
    snap = wait_until(
        lambda: r.snap().mode is Mode.HOLD and r.snap(), duration + 3.0, "the goal reached"
    )
    assert snap.goals[-1].state is GoalState.SUCCEEDED, snap.goals[-1].text
    return snap


def test_a_leg_stuck_in_a_motion_is_locked_and_the_robot_goes_on(rig, wait_until, leg_motion):
    r = rig(
        settings=SimConfig(
            force_noise_std=0.1, stuck_schedule=(StuckLeg(LEG, STICK_AT, Fault.OVERCURRENT),)
        )
    )
    r.enable()
    start = r.snap().positions
    # executing when the leg sticks (on a slow machine it may stick before: the same stop)
    r.move(start + 0.02, fraction=0.25, leg_motion=leg_motion)
    moving = r.sim.sim_time() < STICK_AT
    snap = wait_until(
        lambda: r.snap().latch is not None and r.snap().mode is Mode.HOLD and r.snap(),
        STICK_AT + 5.0,
        "the driver stopped on the stuck leg",
    )
    assert "sp1_leg3" in snap.latch.text, snap.latch.text
    if moving:
        assert snap.goals[-1].state is GoalState.ABORTED, snap.goals[-1].text
    assert r.sim.sim_time() >= STICK_AT
    stuck, faults = r.sim.stuck()
    assert np.flatnonzero(stuck).tolist() == [LEG] and faults[LEG] == Fault.OVERCURRENT

    # the operator locks it where it stands (NaN: its measured length)
    locked = r.driver.lock(["sp1_leg3"], [math.nan])
    assert locked.ok, locked.message
    held = r.snap().positions[LEG]
    assert r.snap().locks.legs == (LEG,) and r.snap().locks.lengths == (held,)
    assert locked.message == f"locked legs: locked sp1_leg3 at {held:.6f} m; now 1 locked: " + (
        f"sp1_leg3 at {held:.6f} m"
    )
    assert r.sim.positions()[LEG] == pytest.approx(held, abs=1e-6)
    # the FAULT of the locked leg is reported, no longer an error, and does not block enable
    wait_until(
        lambda: any(
            c.level is Level.WARN and c.text.startswith("locked actuators sp1_leg3 are fault")
            for c in r.snap().conditions
        ),
        1.0,
        "the tolerated fault",
    )
    r.ready()
    enabled = r.driver.enable(True)
    assert enabled.ok and "the locked sp1_leg3 report fault (overcurrent) (tolerated)" in (
        enabled.message
    )
    assert r.snap().latch is None and r.snap().hold[LEG] == held

    # a trajectory that moves the locked leg is refused, naming it
    here = r.snap().positions
    _, points = leg_motion(here, here - 0.005, r.config.velocity_max)
    refused = r.driver.submit(LEG_NAMES, points)
    assert not refused.ok and refused.message.startswith(
        "trajectory rejected: point 1: the locked leg sp1_leg3 is at"
    )
    assert "plan with it held" in refused.message
    # one that keeps it at its held length runs to its goal
    goal = here - 0.005
    duration, points = held_move(here, goal, held, r.config.velocity_max)
    snap = run_to_goal(r, wait_until, points, duration)
    others = np.arange(24) != LEG
    assert np.max(np.abs(snap.positions[others] - goal[others])) < 1e-4
    assert snap.positions[LEG] == held and r.sim.positions()[LEG] == pytest.approx(held, abs=1e-6)

    # unlocking needs the leg to report ENABLED and track again
    refused = r.driver.lock([], [])
    assert not refused.ok and refused.message == (
        "lock request refused: cannot unlock sp1_leg3: it reports fault, not enabled "
        "(enable first)"
    )
    assert r.snap().locks.legs == (LEG,)
    r.sim.stick([LEG], False)  # repaired: the fault stays latched until an enable
    r.enable()
    wait_until(lambda: r.snap().states[LEG] == ActuatorState.ENABLED, 1.0, "the leg enabled")
    unlocked = r.driver.lock([], [])
    assert unlocked.ok and unlocked.message == (
        "locked legs: unlocked sp1_leg3; now 0 locked (normal mode)"
    )
    here = r.snap().positions
    duration = r.move(here + 0.003, leg_motion=leg_motion)  # the leg moves again
    snap = wait_until(lambda: r.snap().mode is Mode.HOLD and r.snap(), duration + 3.0, "the goal")
    assert snap.goals[-1].state is GoalState.SUCCEEDED, snap.goals[-1].text


def test_a_fault_on_a_locked_leg_does_not_block_execute_one_on_another_leg_does(rig, wait_until):
    r = rig()
    r.enable()
    assert r.driver.lock(["sp1_leg3"], []).ok
    held = r.snap().locks.lengths[0]
    r.sim.fault_actuator([LEG], Fault.OVERCURRENT)
    wait_until(lambda: r.snap().states[LEG] == ActuatorState.FAULT, 1.0, "the locked leg's fault")
    here = r.snap().positions
    duration, points = held_move(here, here + 0.004, held, r.config.velocity_max)
    snap = run_to_goal(r, wait_until, points, duration)
    assert snap.latch is None
    (tolerated,) = [c for c in snap.conditions if "sp1_leg3" in c.text]
    assert (tolerated.level, tolerated.action) == (Level.WARN, Action.NONE)

    r.sim.fault_actuator([3], Fault.OVERCURRENT)  # sp0_leg3 is not locked
    snap = wait_until(lambda: r.snap().latch and r.snap(), 1.0, "the other fault")
    assert snap.latch.text == "actuators sp0_leg3 are fault (overcurrent), expected enabled"
    here = snap.positions
    _, points = held_move(here, here - 0.004, held, r.config.velocity_max)
    assert r.driver.submit(LEG_NAMES, points).ok
    refused = r.driver.execute()
    assert not refused.ok and "latched after 'actuators sp0_leg3 are fault" in refused.message


def test_lock_requests_are_refused_while_executing_and_bad_ones_change_nothing(
    rig, wait_until, leg_motion
):
    r = rig()
    r.ready()
    assert r.driver.lock(["sp1_leg3"], []).ok  # allowed while disabled
    before = r.snap().locks
    same = r.driver.lock(["sp1_leg3"], [])  # the same set: the same object, nothing changes
    assert same.ok and same.message.startswith("locked legs: no change; now 1 locked")
    assert r.snap().locks is before
    held = before.lengths[0]
    moved = r.driver.lock(["sp1_leg3"], [held + 0.00005])  # the exact length a plan uses
    assert moved.ok and moved.message.startswith(
        f"locked legs: held sp1_leg3 at {held + 0.00005:.6f} m (was {held:.6f} m)"
    )
    assert r.driver.lock(["sp1_leg3"], [held]).ok
    before = r.snap().locks
    for names, positions, reason in [
        (["sp9_leg0"], [], "unknown joint 'sp9_leg0'"),
        (["sp1_leg3", "sp1_leg3"], [], "joint 'sp1_leg3' appears twice"),
        (["sp0_leg1"], [0.7], "lock of sp0_leg1 0.700000 m is outside the stroke"),
        (["sp0_leg1"], [0.1, 0.2], "position has 2 values for 1 names"),
    ]:
        result = r.driver.lock(names, positions)
        assert not result.ok and result.message.startswith("lock request refused: ")
        assert reason in result.message
        assert r.snap().locks is before and r.snap().lock_result == result
    assert r.driver.running
    # each refusal is a driver event (the node logs them)
    warnings = [text for _, level, text in r.driver.events_since(0) if level is Level.WARN]
    assert warnings[-1] == result.message
    # unlocking while disabled: the leg neither reports ENABLED nor tracks a setpoint
    refused = r.driver.lock([], [])
    assert not refused.ok and "cannot unlock sp1_leg3: no setpoint is held" in refused.message
    r.enable()
    assert r.driver.lock([], []).ok
    r.move(r.snap().positions + 0.01, leg_motion=leg_motion)
    busy = r.driver.lock(["sp1_leg3"], [])
    assert not busy.ok and busy.message == (
        "lock request refused: cannot change the locked legs while executing: "
        "stop or wait until the driver holds"
    )
    assert not r.snap().locks


def test_a_locked_leg_that_moves_aborts_the_motion(rig, wait_until):
    r = rig(process=False)  # in this process: the leg is pushed in the simulator's bank
    r.enable()
    assert r.driver.lock(["sp1_leg3"], []).ok
    held = r.snap().locks.lengths[0]
    here = r.snap().positions
    duration, points = held_move(here, here + 0.01, held, r.config.velocity_max, fraction=0.5)
    assert r.driver.submit(LEG_NAMES, points).ok
    assert r.driver.execute().ok
    wait_until(lambda: r.snap().mode is Mode.EXECUTING, 1.0, "executing")
    with r.sim._lock:  # the locked leg slips 0.3 mm
        r.sim._bank.positions[LEG] += 0.0003
    snap = wait_until(lambda: r.snap().latch and r.snap(), 1.0, "the slip caught")
    assert snap.latch.text.startswith("locked leg sp1_leg3 moved: measured")
    assert snap.goals[-1].state is GoalState.ABORTED
