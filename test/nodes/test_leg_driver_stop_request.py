"""``/leg_driver/stop_request``: another node stops an execution with a reason the status,
the diagnostics and the log carry (assembler_ros.nodes.leg_driver; the leg_driver node with
its simulator process, real rclpy, private network namespace).

Prints the time from publishing the request to ``/leg_driver/status`` showing the goal
CANCELED (a figure, not asserted).
"""

import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from std_msgs.msg import String
from test_leg_driver_node import context, stack  # noqa: F401 - the fixtures

pytestmark = [pytest.mark.ros, pytest.mark.usefixtures("leak_check")]
REASON = "contact: external force 31.2 N on the end effector (threshold 20.0 N) (from /state)"


def requester(s, wait_until):
    pub = s.client.create_publisher(String, "/leg_driver/stop_request", 10)
    wait_until(lambda: pub.get_subscription_count() > 0, 5.0, "the stop_request subscription")
    return pub


def recording(s):
    """The texts the node logs from now on (driver events and its own lines)."""
    logged, log = [], s.node._log
    s.node._log = lambda level, text: (logged.append(text), log(level, text))
    return logged


def test_a_stop_request_during_an_execution_stops_it_with_the_reason(stack, wait_until):  # noqa: F811
    s = stack()
    pub = requester(s, wait_until)
    logged = recording(s)
    s.start_moving(0.02, fraction=0.9, after=0.3)
    seen = len(s.status)
    sent = time.monotonic()
    pub.publish(String(data=REASON))
    wait_until(
        lambda: len(s.status) > seen and s.goal_state() == GoalStatus.STATUS_CANCELED,
        2.0,
        "CANCELED",
    )
    latency = time.monotonic() - sent
    print(f"\nstop_request -> /leg_driver/status CANCELED: {1e3 * latency:.1f} ms")
    d = s.wait_diag(lambda d: s.value(d, "mode") == "hold", "mode hold")
    assert d.message == f"hold: stopped: {REASON} (latched: enable to re-arm)"
    assert s.value(d, "latched") == f"stopped: {REASON}"
    goals = s.diag("leg_driver: trajectory")
    assert any(kv.value == f"CANCELED: stopped: {REASON}" for kv in goals.values)
    wait_until(
        lambda: any(t.startswith(f"stop request: stopped: {REASON}: braking") for t in logged),
        2.0,
        "the stop logged with its reason",
    )
    seen = len(s.setpoints)  # holding: the same setpoints, the legs where they stopped
    wait_until(lambda: len(s.setpoints) >= seen + 3, 2.0, "setpoints while holding")
    last = [np.array(m.position) for m in s.setpoints[-3:]]
    assert np.array_equal(last[0], last[1]) and np.array_equal(last[1], last[2])
    assert np.max(np.abs(s.measured() - last[-1])) < 1e-5
    for _ in range(3):  # repeated while latched: harmless
        pub.publish(String(data=REASON))
    wait_until(
        lambda: s.node.driver.snapshot().counters.get("stop_requests_ignored", 0) == 3,
        2.0,
        "the repeats counted",
    )
    assert s.node.driver.snapshot().counters["stop_requests"] == 1
    here = s.measured()
    s.send([(0.0, here), (0.5, here + 0.002)])
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_ACCEPTED, 2.0, "accepted")
    refused = s.call("execute")
    assert not refused.success and f"latched after 'stopped: {REASON}'" in refused.message


def test_an_empty_reason_is_refused_logged_and_stops_nothing(stack, wait_until):  # noqa: F811
    s = stack()
    pub = requester(s, wait_until)
    logged = recording(s)
    duration = s.start_moving(0.005, after=0.1)
    pub.publish(String(data=""))
    wait_until(
        lambda: any(t.startswith("stop request refused: no reason given") for t in logged),
        2.0,
        "the refusal logged",
    )
    assert s.node.driver.snapshot().counters["stop_requests_refused"] == 1
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_SUCCEEDED, duration + 2.0, "SUCCEEDED")
