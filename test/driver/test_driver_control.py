"""The control loop with the simulator, no ROS (assembler_ros.driver.control).

The simulator runs in a process of its own on the ipc bus (its frames never wait for this
process's GIL), except for the tests that reach into it or need a FaultyBus: those share
this process and python-can's virtual bus with it (``rig(process=False)``).
"""

import time
import uuid

import can
import numpy as np
import pytest

from assembler_ros.can import protocol as P
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.can.protocol import ActuatorState, load_protocol
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import LegDriver
from assembler_ros.driver.goals import GoalState
from assembler_ros.driver.safety import Level, Mode

PROTO = load_protocol()
# a sent set's bus timestamp trails its control tick by a varying ~0.1 ms of the 10 ms
SEND_JITTER = 1.05
NOTICE_WAIT = 3.0  # s for the driver to report frames it did not send or cannot read


def test_trajectory_reaches_the_goal_with_statics_forces(
    rig, config, random_valid_stack, wait_until, leg_motion
):
    r = rig()
    r.enable()
    goal = chain_leg_lengths(config, random_valid_stack(np.random.default_rng(5))).reshape(24)
    duration = r.move(goal, leg_motion=leg_motion)
    snap = wait_until(lambda: r.snap().mode is Mode.HOLD and r.snap(), duration + 2.0, "the goal")
    assert snap.goals[-1].state is GoalState.SUCCEEDED, snap.goals[-1].text
    assert np.max(np.abs(snap.positions - goal)) < 1e-4
    np.testing.assert_allclose(snap.forces, r.sim.true_forces(), atol=6 * 0.1)
    sent = r.sent_setpoints()
    assert np.all((sent >= config.length_min) & (sent <= config.length_max))
    assert np.max(np.abs(np.diff(sent, axis=0))) <= r.config.velocity_max * 2 * r.config.period


def test_one_trajectory_at_a_time_and_a_loaded_one_is_replaced(rig, wait_until, leg_motion):
    r = rig()
    r.enable()
    start = r.snap().positions
    _, points = leg_motion(start, start + 0.005, r.config.velocity_max)
    assert r.driver.submit(LEG_NAMES, points).ok
    assert r.driver.submit(LEG_NAMES, points).ok  # replaces the first, not started
    assert [g.state for g in r.snap().goals] == [GoalState.CANCELED, GoalState.ACCEPTED]
    assert r.driver.execute().ok
    busy = r.driver.submit(LEG_NAMES, points)
    assert not busy.ok and "busy executing another" in busy.message
    assert "busy executing another" in r.snap().last_rejection
    again = r.driver.execute()
    assert not again.ok and "no trajectory loaded" in again.message


def test_stop_brakes_holds_and_latches_until_enable(rig, wait_until, leg_motion):
    r = rig()
    r.enable()
    start = r.snap().positions
    r.move(start + 0.02, fraction=0.9, leg_motion=leg_motion)
    wait_until(lambda: np.max(np.abs(r.snap().setpoint_velocities)) > 0.02, 1.0, "full speed")
    result = r.driver.stop()
    assert result.ok and "braking from 0.02" in result.message
    snap = wait_until(lambda: r.snap().mode is Mode.HOLD and r.snap(), 1.0, "hold")
    assert snap.goals[-1].state is GoalState.CANCELED and snap.latch.text == "stopped by request"
    wait_until(
        lambda: (
            np.array_equal(r.snap().setpoints, snap.setpoints)
            and r.snap().setpoint_stamp > snap.setpoint_stamp + 2 * r.config.period
        ),
        1.0,
        "holding",
    )
    # over the real time between sets: a late control cycle samples the ramp further on
    t, sent = r.sent_setpoints(times=True)
    speeds = np.abs(np.diff(sent[:, 0])) / np.diff(t)
    assert speeds[-1] == 0.0 and np.max(speeds) <= r.config.velocity_max * SEND_JITTER
    _, points = leg_motion(snap.positions, start, r.config.velocity_max)
    assert r.driver.submit(LEG_NAMES, points).ok
    refused = r.driver.execute()
    assert (
        not refused.ok
        and "latched after 'stopped by request': call enable to re-arm" in refused.message
    )
    r.enable()
    assert r.driver.execute().ok


def test_no_automatic_re_enable_after_a_fault_clears(rig, wait_until):
    r = rig()
    r.enable()
    r.sim.silence_feedback([0])
    snap = wait_until(lambda: r.snap().latch and r.snap(), 1.0, "the stale-feedback fault")
    assert (
        "feedback of sp0_leg0, sp0_leg1, sp0_leg2 is" in snap.latch.text
        and snap.level is Level.ERROR
    )
    refused = r.driver.enable(True)
    assert not refused.ok and "cannot enable: feedback of sp0_leg0" in refused.message
    r.sim.silence_feedback([0], False)
    wait_until(lambda: not r.snap().conditions, 1.0, "fresh feedback")
    assert (
        r.snap().latch is not None and r.snap().mode is Mode.HOLD
    )  # still latched: nothing re-armed
    r.enable()
    assert r.snap().latch is None


def test_enable_that_the_actuators_do_not_confirm_fails_and_disables(rig, monkeypatch):
    r = rig(process=False, command_timeout=0.3)  # in this process: its bank is monkeypatched
    r.ready()
    monkeypatch.setattr(
        r.sim._bank, "command", lambda command: None
    )  # firmware that ignores commands
    result = r.driver.enable(True)
    assert not result.ok and result.message.startswith(
        "enable not confirmed within 0.3 s by sp0_leg0"
    )
    assert r.snap().mode is Mode.DISABLED


def test_the_guard_never_sends_a_bad_setpoint(rig, wait_until, leg_motion):
    r = rig()
    r.enable()
    r.move(r.snap().positions + 0.005, leg_motion=leg_motion)
    plan = r.driver._plan
    real = plan.sample

    def monkey(t):  # a broken interpolator
        return (
            real(t)[0] + (0.2 if t > 0.1 else 0.0),
            real(t)[1],
        )

    plan.sample = monkey
    snap = wait_until(lambda: r.snap().latch and r.snap(), 1.0, "the guard")
    assert snap.latch.text.startswith("setpoint guard refused to send: setpoint of sp0_leg0")
    assert "outside [0.38044, 0.580434] m" in snap.latch.text
    assert snap.goals[-1].state is GoalState.ABORTED
    sent = r.sent_setpoints()
    assert np.all(sent <= r.config.length_max) and np.max(np.abs(np.diff(sent, axis=0))) < 0.001


def test_transient_send_failure_warns_persistent_one_holds(rig, wait_until):
    r = rig(process=False)  # the driver on a FaultyBus
    r.enable()
    r.bus.fill_tx_buffer()
    snap = wait_until(lambda: r.snap().latch and r.snap(), 1.0, "the transmit fault")
    assert snap.latch.text.startswith(
        "CAN transmit failed in 3 consecutive cycles (Failed to transmit: "
        "No buffer space available"
    )
    r.bus.fill_tx_buffer(False)
    assert snap.counters["tx_failed"] > 0


def test_foreign_and_malformed_frames_are_reported(rig, wait_until):
    r = rig()
    r.ready()
    r.sniffer.send(PROTO.setpoints(np.full(24, 0.48))[0])
    r.sniffer.send(can.Message(arbitration_id=0x555, data=bytes(2), is_extended_id=False))
    r.sniffer.send(P.error_frame(P.ERR_CRTL, P.CRTL_RX_WARNING))
    notices = (
        "CAN controller reports: controller; controller: rx warning",
        "another host transmits on the leg bus (SetpointFrame 0x100)",
        "malformed frame ignored: frame 0x555: unknown id",
    )

    def reported():
        snap = r.snap()
        texts = [c.text for c in snap.conditions]
        return all(any(t.startswith(n) for t in texts) for n in notices) and snap

    # a loaded machine may add a passing staleness notice: the three are looked for, not counted
    snap = wait_until(reported, NOTICE_WAIT, "three notices")
    assert snap.counters["rx_malformed"] == 1 and snap.counters["error_frames"] == 1


def test_reconfigure_and_safe_stop(rig, config, wait_until, leg_motion):
    r = rig(process=False)  # in this process: the bank's velocities are read
    r.enable()
    assert r.driver.reconfigure(r.config.replace(rate_hz=200.0)).ok
    wait_until(lambda: r.driver.timing().window > 50, 2.0, "cycles at 200 Hz")
    assert r.driver.timing().rate_hz == pytest.approx(200.0, rel=0.05)
    refused = r.driver.reconfigure(r.config.replace(channel="other"))
    assert not refused.ok and "channel cannot change while running" in refused.message
    r.move(r.snap().positions + 0.01, leg_motion=leg_motion)
    assert not r.driver.reconfigure(r.config).ok
    summary = r.driver.safe_stop()
    assert summary == "safe stop from executing: at rest, actuators disabled (they hold unpowered)"
    states, _ = r.sim.states()
    assert np.all(states == ActuatorState.DISABLED) and not np.any(r.sim._bank.velocities)


def test_a_late_cycle_reads_the_frames_already_queued(config):
    # A cycle that starts after its deadline (a descheduled thread) must not judge feedback
    # that sits unread in the receive queue as stale.
    channel = f"late-{uuid.uuid4().hex[:8]}"
    driver = LegDriver(
        driver_config({"channel": channel}, config),
        can.Bus(interface="virtual", channel=channel),
        owns_bus=True,
    )
    device = can.Bus(interface="virtual", channel=channel)
    try:
        lengths = np.linspace(0.40, 0.56, 24)
        for msg in PROTO.feedback(lengths):
            device.send(msg)
        driver._receive_until(time.monotonic() - 1.0)
        np.testing.assert_allclose(driver._meas.positions, lengths, atol=1e-6)
    finally:
        device.shutdown()
        driver.close()


def test_a_trajectory_sent_while_executing_is_refused_before_it_is_read(
    rig, wait_until, leg_motion, monkeypatch
):
    """Validation came before the busy check: a huge trajectory froze the loop, then replaced the
    motion."""
    from assembler_ros.driver import control

    r = rig()
    r.enable()
    start = r.snap().positions
    r.move(start + 0.005, leg_motion=leg_motion)
    running = r.snap().goals[-1].goal_id
    monkeypatch.setattr(control, "validate", lambda *a: pytest.fail("validated while executing"))
    busy = r.driver.submit(LEG_NAMES, [])
    assert not busy.ok and "busy executing another" in busy.message
    assert r.snap().mode is Mode.EXECUTING and r.snap().goals[-1].goal_id == running


def test_the_brake_after_a_frozen_loop_never_steps_past_what_the_actuators_can_do(
    rig, wait_until, leg_motion
):
    """A frozen control loop (here: a request that sleeps on its thread) while moving at speed:
    the first brake step was 0.5 v dt, 26.6 mm after a 2 s freeze, and the guard passed it."""
    from assembler_ros.driver.request_queue import Result

    r = rig()
    r.enable()
    start = r.snap().positions
    r.move(start + 0.02, fraction=0.9, leg_motion=leg_motion)
    wait_until(lambda: np.max(np.abs(r.snap().setpoint_velocities)) > 0.02, 1.0, "full speed")
    r.sent_setpoints()  # drop what came before
    r.driver._call(lambda now: time.sleep(0.3) or Result(True, "frozen"))
    wait_until(
        lambda: r.snap().mode is not Mode.EXECUTING and not np.any(r.snap().setpoint_velocities),
        2.0,
        "braked to rest",
    )
    sent = r.sent_setpoints()
    steps = np.max(np.abs(np.diff(sent, axis=0)), axis=1)
    assert np.max(steps) <= r.config.velocity_max * r.config.step_interval_max + 1e-6
    stop_distance = r.config.velocity_max**2 / (2 * r.config.acceleration_max)
    assert (
        np.max(np.abs(sent[-1] - sent[0]))
        <= stop_distance + r.config.velocity_max * r.config.period + 1e-6
    )


def test_a_start_far_from_the_measured_lengths_is_named_at_execute(rig, leg_motion):
    """A trajectory planned from a false pose: the reason was 'slow the trajectory down'."""
    from assembler_ros.driver.trajectory import TrajectoryPoint

    r = rig()
    r.enable()
    start = r.snap().positions
    off = start.copy()
    off[7] += 0.005
    points = [TrajectoryPoint(0.05, off.tolist()), TrajectoryPoint(2.0, (off + 0.002).tolist())]
    assert r.driver.submit(LEG_NAMES, points).ok
    result = r.driver.execute()
    assert not result.ok
    assert "its start is 5.000 mm from the measured length of sp1_leg1" in result.message
    assert "planned from another pose" in result.message and "slow" not in result.message


def test_a_host_stall_delays_the_motion_instead_of_stopping_it(rig, wait_until, leg_motion):
    """The control loop stalled 60 ms (here: a request sleeping on its thread): every leg's
    feedback looked 60+ ms old and the driver stopped for stale devices that had answered
    every heartbeat it sent. Now the stall is reported as the host's, the plan clock waits,
    and the motion reaches its goal; a device that stops answering still trips in 3 cycles."""
    from assembler_ros.driver.request_queue import Result

    r = rig()
    r.enable()
    start = r.snap().positions
    duration = r.move(start + 0.01, fraction=0.8, leg_motion=leg_motion)
    wait_until(lambda: np.max(np.abs(r.snap().setpoint_velocities)) > 0.015, 1.0, "moving")
    r.sent_setpoints()
    r.driver._call(lambda now: time.sleep(0.06) or Result(True, "stalled"))
    snap = wait_until(lambda: r.snap().mode is Mode.HOLD and r.snap(), duration + 2.0, "the goal")
    assert snap.goals[-1].state is GoalState.SUCCEEDED, snap.goals[-1].text
    assert snap.latch is None and snap.counters["stalls"] >= 1
    sent = r.sent_setpoints()
    assert (
        np.max(np.abs(np.diff(sent, axis=0)))
        <= r.config.velocity_max * r.config.step_interval_max + 1e-6
    )
    r.sim.silence_feedback([0])
    wait_until(
        lambda: r.snap().latch is not None and "ms old (limit 30 ms)" in r.snap().latch.text,
        1.0,
        "a silent device caught",
    )


def idle_driver(config):
    """A driver whose loop is not started, on a virtual bus of its own (close it)."""
    channel = f"idle-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=channel)
    return LegDriver(driver_config({"channel": channel}, config), bus, owns_bus=True)


def test_execute_reads_the_published_snapshot_not_the_loops_state(config, leg_motion):
    from assembler_ros.driver.trajectory import validate

    driver = idle_driver(config)
    try:
        start = np.full(24, 0.48)
        _, points = leg_motion(start, start + 0.005, driver.config.velocity_max)
        trajectory = validate(LEG_NAMES, points, driver.config)
        driver._loaded = (trajectory, uuid.uuid4().bytes)  # the loop's state, not yet published
        assert "no trajectory loaded" in driver.execute().message
        driver._snapshot = driver._make_snapshot()
        assert driver.snapshot().trajectory is trajectory and driver.snapshot().loaded
        assert driver.execute().message == "not enabled (mode disabled): call enable first"
        driver._hold = start  # again not published
        assert driver.execute().message == "not enabled (mode disabled): call enable first"
        driver._snapshot = driver._make_snapshot()
        assert (
            np.array_equal(driver.snapshot().hold, start) and driver.snapshot().hold is not start
        )
    finally:
        driver.close()


def test_an_illegal_mode_transition_raises_and_leaves_the_mode(config):
    driver = idle_driver(config)
    try:
        driver._set_mode(Mode.DISABLED)  # staying is no transition
        with pytest.raises(RuntimeError, match="illegal mode transition disabled -> executing"):
            driver._set_mode(Mode.EXECUTING)
        assert driver._mode is Mode.DISABLED
    finally:
        driver.close()
