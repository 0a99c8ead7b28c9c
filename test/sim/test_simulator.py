"""The simulator on a virtual bus, driven by a bare host bus (assembler_ros.sim.simulator)."""

import re
import uuid

import can
import numpy as np
import pytest

from assembler_ros.can import protocol as P
from assembler_ros.can.protocol import ActuatorState, Command, Fault, load_protocol
from assembler_ros.sim.simulator import (
    SimConfig,
    Simulator,
    StuckLeg,
    fault_named,
    rest_lengths,
)

PROTO = load_protocol()


@pytest.fixture
def rig(config):
    """(simulator, host bus) on a fresh virtual channel; the simulator has no noise."""
    channel = f"sim-{uuid.uuid4().hex[:8]}"
    host = can.Bus(interface="virtual", channel=channel)
    sim = Simulator.open(
        "virtual", channel, config, SimConfig(force_noise_std=0.0, heartbeat_timeout=0.2)
    ).start()
    yield sim, host
    sim.close()
    host.shutdown()


def collect(host, seconds):
    """Decoded frames received within ``seconds`` (bounded)."""
    import time

    out, deadline = [], time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = host.recv(timeout=left)
        if msg is not None:
            out.append(PROTO.decode(msg))
    return out


def enable_and_stream(host, target, cycles):
    """Enable the actuators and stream ``target`` (24,) m with a heartbeat for ``cycles`` x
    10 ms."""
    host.send(PROTO.heartbeat(100))  # alive first, or the enable times out at once
    host.send(PROTO.command(Command.ENABLE))
    for k in range(cycles):
        host.send(PROTO.heartbeat(k))
        for msg in PROTO.setpoints(target):
            host.send(msg)
        collect(host, 0.01)


def answer(host, counter, seconds=0.05):
    host.send(PROTO.heartbeat(counter))
    return collect(host, seconds)


def test_each_heartbeat_is_answered_with_feedback_and_load_cells(rig, config):
    sim, host = rig
    frames = answer(host, 1)
    feedback = sorted((f for f in frames if isinstance(f, P.FeedbackFrame)), key=lambda f: f.group)
    cells = sorted((f for f in frames if isinstance(f, P.LoadCellFrame)), key=lambda f: f.group)
    assert [f.group for f in feedback] == list(range(8)) and [f.group for f in cells] == list(
        range(8)
    )
    np.testing.assert_allclose(
        np.concatenate([f.positions for f in feedback]), rest_lengths(config), atol=0.5e-6
    )
    np.testing.assert_allclose(
        np.concatenate([f.forces for f in cells]), sim.true_forces(), atol=0.5e-3
    )
    assert not [
        f for f in answer(host, 1) if isinstance(f, P.FeedbackFrame)
    ]  # same counter: not a new beat


def test_status_is_periodic_and_sent_on_change(rig):
    sim, host = rig
    statuses = [f for f in collect(host, 0.35) if isinstance(f, P.StatusFrame)]
    assert len(statuses) >= 6 and {f.group for f in statuses} == {0, 1, 2}  # every 100 ms
    host.send(PROTO.heartbeat(2))  # alive first, or the enable times out at once
    host.send(PROTO.command(Command.ENABLE))
    changed = [f for f in collect(host, 0.05) if isinstance(f, P.StatusFrame)]
    # every group reports the change at once (a periodic DISABLED one may precede it)
    assert {f.group for f in changed if all(s is ActuatorState.ENABLED for s in f.states)} == {
        0,
        1,
        2,
    }, changed


def test_enabled_actuators_follow_setpoints_and_stop_without_heartbeat(rig, config, wait_until):
    sim, host = rig
    target = rest_lengths(config) + 0.002
    enable_and_stream(host, target, 30)
    np.testing.assert_allclose(sim.positions(), target, atol=0.5e-6)  # the wire rounds to 1 um
    wait_until(
        lambda: np.all(sim.states()[1] == Fault.HEARTBEAT_TIMEOUT), 1.0, "heartbeat timeout"
    )
    assert np.all(sim.states()[0] == ActuatorState.QUICK_STOP)


def test_fault_injection_silence_spike_fault_error_frame(rig):
    sim, host = rig
    sim.silence_feedback([4])
    sim.silence_load_cells([23])
    sim.spike_load_cell([0], 900.0)
    frames = answer(host, 1)
    assert sorted(f.group for f in frames if isinstance(f, P.FeedbackFrame)) == [
        0,
        2,
        3,
        4,
        5,
        6,
        7,
    ]
    cells = {f.group: f for f in frames if isinstance(f, P.LoadCellFrame)}
    assert sorted(cells) == list(range(7))
    assert cells[0].forces[0] == pytest.approx(sim.true_forces()[0] + 900.0, abs=1e-3)
    sim.fault_actuator([5], Fault.OVERCURRENT)
    status = [f for f in collect(host, 0.05) if isinstance(f, P.StatusFrame) and f.group == 0]
    assert (
        status[-1].states[5] is ActuatorState.FAULT and status[-1].faults[5] is Fault.OVERCURRENT
    )
    sim.inject_error_frame(P.ERR_BUSOFF)
    errors = [f for f in collect(host, 0.05) if isinstance(f, P.ErrorFrame)]
    assert errors and errors[0].fatal and errors[0].description == "bus-off"


def test_stuck_actuator_and_drop_rate(rig, config):
    sim, host = rig
    sim.stick([1])
    target = rest_lengths(config) + 0.001
    enable_and_stream(host, target, 20)
    positions = sim.positions()
    assert positions[1] == pytest.approx(target[1] - 0.001) and positions[2] == pytest.approx(
        target[2]
    )
    sim.set_drop_rate(0.5)
    before = sim.stats()
    for k in range(100, 140):
        answer(host, k, 0.005)
    after = sim.stats()
    dropped, handled = (
        after.dropped - before.dropped,
        after.sent - before.sent + after.received - before.received,
    )
    assert 0.35 < dropped / (dropped + handled) < 0.65
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        sim.set_drop_rate(1.5)


def test_a_stuck_leg_with_a_fault_reports_it_over_can(rig, config):
    sim, host = rig
    target = rest_lengths(config) + 0.001
    enable_and_stream(host, target, 5)
    sim.stick([9], fault=Fault.OVERCURRENT)
    here = sim.positions()[9]
    enable_and_stream(host, target, 20)  # an enable does not clear a jam's fault
    status = [f for f in collect(host, 0.15) if isinstance(f, P.StatusFrame)]
    group = next(f for f in status if f.group == 1)  # legs 8..15
    assert group.states[1] == ActuatorState.FAULT and group.faults[1] == Fault.OVERCURRENT
    assert sim.positions()[9] == here and sim.positions()[8] == pytest.approx(target[8])
    stuck, faults = sim.stuck()
    assert np.flatnonzero(stuck).tolist() == [9] and faults[9] == Fault.OVERCURRENT


def test_a_leg_sticks_at_the_scheduled_sim_time(config):

    channel = f"sim-{uuid.uuid4().hex[:8]}"
    host = can.Bus(interface="virtual", channel=channel)
    settings = SimConfig(
        force_noise_std=0.0,
        heartbeat_timeout=0.2,
        stuck_schedule=(StuckLeg(9, 0.4, Fault.OVERCURRENT), StuckLeg(3, 0.2)),
    )
    sim = Simulator.open("virtual", channel, config, settings)
    try:
        assert sim.sim_time() == 0.0  # not started
        sim.start()
        target = rest_lengths(config) + 0.002
        enable_and_stream(host, target, 5)
        assert not np.any(sim.stuck()[0]) and sim.sim_time() < 0.2
        while sim.sim_time() < 0.6:
            enable_and_stream(host, target, 1)
        stuck, faults = sim.stuck()
        assert np.flatnonzero(stuck).tolist() == [3, 9]
        assert faults[3] == Fault.NONE and faults[9] == Fault.OVERCURRENT
        states, codes = sim.states()
        assert states[9] == ActuatorState.FAULT and codes[9] == Fault.OVERCURRENT
        assert states[3] == ActuatorState.ENABLED  # stuck without a fault: it does not notice
        held = sim.positions()[[3, 9]]
        enable_and_stream(host, target + 0.003, 30)  # the others follow, the stuck ones hold
        assert np.array_equal(sim.positions()[[3, 9]], held)
        assert sim.positions()[0] == pytest.approx(target[0] + 0.003)
    finally:
        sim.close()
        host.shutdown()


@pytest.mark.parametrize(
    "entry, message",
    [
        (dict(leg=24, at=1.0), "stuck leg 24 is not a leg index 0..23"),
        (dict(leg=True, at=1.0), "expected a leg index 0..23, got True"),
        (dict(leg=3, at=-1.0), "stuck leg 3: at must be finite and >= 0 s, got -1.0"),
        (dict(leg=3, at=float("nan")), "at must be finite"),
        (dict(leg=3, at=1.0, fault=99), "99 is not a valid Fault"),
    ],
)
def test_a_bad_schedule_is_refused(entry, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        StuckLeg(**entry)
    with pytest.raises(ValueError, match="stuck_schedule: expected StuckLeg entries"):
        SimConfig(stuck_schedule=((3, 1.0),))


def test_faults_by_name():
    assert fault_named("overcurrent") is Fault.OVERCURRENT
    assert fault_named("") is None and fault_named("none") is None
    with pytest.raises(ValueError, match="unknown fault 'jam': expected one of '', 'none', "):
        fault_named("jam")


def test_malformed_frames_are_counted_not_fatal(rig):
    sim, host = rig
    host.send(can.Message(arbitration_id=0x100, data=bytes(3), is_extended_id=False))
    frames = answer(host, 1)
    assert sim.stats().bad_frames == 1 and "HostSetpoint0" in sim.stats().last_error
    assert any(isinstance(f, P.FeedbackFrame) for f in frames)


def test_config_is_validated_and_start_is_once(config):
    with pytest.raises(ValueError, match="heartbeat_timeout"):
        SimConfig(heartbeat_timeout=0.0)
    sim = Simulator.open("virtual", f"sim-{uuid.uuid4().hex[:8]}", config)
    with sim:
        with pytest.raises(RuntimeError, match="already started"):
            sim.start()


def test_a_late_device_thread_takes_the_queued_heartbeats_before_judging_the_host(config):
    # Frames that waited in the queue while the device thread was descheduled (it shares a
    # GIL) are the host's, on time: no heartbeat-timeout quick stop for them.
    import time

    channel = f"late-{uuid.uuid4().hex[:8]}"
    host = can.Bus(interface="virtual", channel=channel)
    sim = Simulator.open(
        "virtual", channel, config, SimConfig(force_noise_std=0.0, heartbeat_timeout=0.1)
    )
    try:
        host.send(PROTO.heartbeat(1))
        host.send(PROTO.command(Command.ENABLE))
        for k in range(2, 6):
            host.send(PROTO.heartbeat(k))
        time.sleep(0.3)  # the thread starts late: 3 heartbeat timeouts after the simulator opened
        sim.start()
        time.sleep(0.03)  # drained, and well inside the heartbeat timeout since the last one
        states, faults = sim.states()
        assert np.all(states == ActuatorState.ENABLED) and np.all(faults == Fault.NONE), (
            states,
            faults,
        )
    finally:
        sim.close()
        host.shutdown()
