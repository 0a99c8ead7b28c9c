"""The stop another node asks for (assembler_ros.driver.control.LegDriver.stop_request): the
normal stop with the reason, ignored where a stop changes nothing, refused without a usable
reason."""

import numpy as np
import pytest

from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.driver.control import STOP_REASON_MAX, stop_request_refusal
from assembler_ros.driver.goals import GoalState
from assembler_ros.driver.safety import Level, Mode

REASON = "contact: external force 31.2 N on the end effector (threshold 20.0 N) (from /state)"
REPEATS = 5  # requests a detector sends while the contact lasts


def texts(driver, level=None):
    return [t for _, lv, t in driver.events_since(0) if level is None or lv is level]


def start_moving(r, wait_until, leg_motion):
    r.enable()
    r.move(r.snap().positions + 0.02, fraction=0.9, leg_motion=leg_motion)
    wait_until(lambda: np.max(np.abs(r.snap().setpoint_velocities)) > 0.02, 1.0, "full speed")


def test_a_stop_request_stops_an_execution_with_its_reason(rig, wait_until, leg_motion):
    r = rig()
    start_moving(r, wait_until, leg_motion)
    result = r.driver.stop_request(REASON)
    assert result.ok and result.message.startswith(f"stopped: {REASON}: braking from 0.02")
    snap = r.snap()  # the answer comes after the cycle's snapshot
    assert snap.mode is Mode.STOPPING and snap.latch.text == f"stopped: {REASON}"
    assert snap.goals[-1].state is GoalState.CANCELED and snap.goals[-1].text == snap.latch.text
    for _ in range(REPEATS):  # while braking, then holding: nothing more happens
        again = r.driver.stop_request(REASON)
        assert again.ok and again.message.startswith("stop request ignored (")
    snap = wait_until(lambda: r.snap().mode is Mode.HOLD and r.snap(), 1.0, "hold")
    again = r.driver.stop_request("contact: another one")
    assert again.message.startswith(
        f"stop request ignored (hold, latched after 'stopped: {REASON}'"
    )
    assert snap.message == f"hold: stopped: {REASON} (latched: enable to re-arm)"
    assert [g.state for g in snap.goals] == [GoalState.CANCELED]
    assert r.snap().counters["stop_requests"] == 1
    assert r.snap().counters["stop_requests_ignored"] == REPEATS + 1
    warned = [t for t in texts(r.driver, Level.WARN) if t.startswith("stop request: ")]
    assert warned == [f"stop request: {result.message}"]
    # repeated within the notice's hold: logged once
    assert sum(t.startswith("stop request ignored") for t in texts(r.driver)) == 1
    _, points = leg_motion(snap.positions, snap.positions - 0.005, r.config.velocity_max)
    assert r.driver.submit(LEG_NAMES, points).ok
    refused = r.driver.execute()
    assert not refused.ok and f"latched after 'stopped: {REASON}'" in refused.message
    r.enable()  # the explicit enable re-arms, as after any stop
    assert r.driver.execute().ok


def test_where_a_stop_changes_nothing_the_request_is_ignored_and_in_hold_it_latches(rig):
    r = rig()
    r.ready()
    ignored = r.driver.stop_request(REASON)
    assert (
        ignored.ok
        and ignored.message == f"stop request ignored (disabled: nothing moves): {REASON}"
    )
    assert r.snap().mode is Mode.DISABLED and r.snap().latch is None
    r.enable()
    held = r.driver.stop_request(REASON)  # holding: latched, as the stop service does
    assert held.ok and r.snap().mode is Mode.HOLD and r.snap().latch.text == f"stopped: {REASON}"
    counters = r.snap().counters
    assert counters["stop_requests"] == 1 and counters["stop_requests_ignored"] == 1


@pytest.mark.parametrize(
    "reason, why",
    [
        ("", "no reason given"),
        ("  ", "no reason given"),
        (None, "no reason given"),
        ("x" * (STOP_REASON_MAX + 1), f"a reason of {STOP_REASON_MAX + 1} characters, more than"),
        ("contact\nsecond line", "the reason is not one printable line"),
    ],
)
def test_a_reason_that_the_status_cannot_carry_is_refused(reason, why):
    refusal = stop_request_refusal(reason)
    assert refusal is not None and refusal.startswith(f"stop request refused: {why}")


def test_a_usable_reason_is_accepted():
    assert stop_request_refusal(REASON) is None
    assert stop_request_refusal("x" * STOP_REASON_MAX) is None


def test_a_refused_request_stops_nothing_and_is_counted(rig, wait_until, leg_motion):
    r = rig()
    start_moving(r, wait_until, leg_motion)
    for reason in ("", "", "x" * 600):
        result = r.driver.stop_request(reason)
        assert not result.ok and result.message.startswith("stop request refused: ")
    snap = r.snap()
    assert snap.mode is Mode.EXECUTING and snap.latch is None
    assert snap.counters["stop_requests_refused"] == 3 and "stop_requests" not in snap.counters
    assert any(c.level is Level.WARN and "stop request refused" in c.text for c in snap.conditions)
    assert sum(t.startswith("stop request refused") for t in texts(r.driver, Level.WARN)) == 2
