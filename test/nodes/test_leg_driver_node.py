"""The leg_driver node with real rclpy and the simulator (private network namespace): the node's
own (``simulate``: a process of its own on the ipc bus), or, for the tests that reach into it or
fill the bus's transmit buffer, one in this process on python-can's virtual bus.

Checks that a trajectory streamed to the simulator ends within 0.1 mm of the goal with
load-cell efforts equal to the core's statics within the simulated noise; that every safety
behaviour, triggered by its fault, ends in hold with the right diagnostic; and that malformed
trajectories are rejected with reasons and the node stays alive.
"""

import re
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from assembler_ros.can import protocol as P
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.can.protocol import ActuatorState, Fault
from assembler_ros.core.chain import compose
from assembler_ros.core.fk import forward_kinematics
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.statics import leg_forces
from assembler_ros.driver.goals import GoalState
from assembler_ros.nodes.common import BackgroundSpinner
from assembler_ros.nodes.leg_driver import PARAMETERS, LegDriverNode
from assembler_ros.sim.faulty_bus import FaultyBus
from assembler_ros.sim.simulator import SimConfig, Simulator

pytestmark = [pytest.mark.ros, pytest.mark.usefixtures("leak_check")]
NOISE = 0.2  # N, the simulator's load-cell noise


@pytest.fixture(scope="module")
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


ENABLE_TRIES = 3  # enables tried before a test gives up (see Stack.enable)


class Stack:
    """Simulator + leg_driver node + a client node, spun by one executor thread. ``process``:
    the node's simulator process (default SimConfig: noise NOISE); else a simulator in this
    process, the node on a FaultyBus."""

    def __init__(self, context, assembler, wait_until, params, process):
        self.wait_until = wait_until
        self.channel = f"node-{uuid.uuid4().hex[:8]}"
        overrides = [
            Parameter("channel", value=self.channel),
            Parameter("publish_rate_hz", value=100.0),
        ]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        if process:
            self.bus = None
            self.node = LegDriverNode(
                context=context,
                parameter_overrides=overrides + [Parameter("simulate", value=True)],
            )
            self.sim = self.node.sim
        else:
            self.sim = Simulator.open(
                "virtual", self.channel, assembler, SimConfig(force_noise_std=NOISE)
            ).start()
            self.bus = FaultyBus(self.channel)
            self.node = LegDriverNode(bus=self.bus, context=context, parameter_overrides=overrides)
        self.client = rclpy.create_node(f"client_{uuid.uuid4().hex[:8]}", context=context)
        self.joint_states: list[JointState] = []
        self.setpoints: list[JointState] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.status: list[GoalStatusArray] = []
        c = self.client
        c.create_subscription(JointState, "/joint_states", self.joint_states.append, 50)
        c.create_subscription(JointState, "/leg_driver/setpoints", self.setpoints.append, 50)
        c.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 50)
        c.create_subscription(
            GoalStatusArray,
            "/leg_driver/status",
            self.status.append,
            rclpy.qos.QoSProfile(depth=1, durability=rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL),
        )
        self.trajectory_pub = c.create_publisher(JointTrajectory, "/leg_driver/trajectory", 10)
        self.services = {
            n: c.create_client(t, f"/leg_driver/{n}")
            for n, t in (("enable", SetBool), ("execute", Trigger), ("stop", Trigger))
        }
        self.executor = SingleThreadedExecutor(context=context)  # as the node's main()
        self.executor.add_node(self.node)
        self.executor.add_node(c)
        self.spinner = BackgroundSpinner(self.executor, "test-executor").start()
        wait_until(
            lambda: all(s.service_is_ready() for s in self.services.values()), 5.0, "the services"
        )
        wait_until(
            lambda: self.trajectory_pub.get_subscription_count() > 0,
            5.0,
            "the trajectory subscription",
        )

    def close(self):
        if self.bus is not None:
            self.bus.fill_tx_buffer(False)
        self.node.shutdown()
        self.spinner.stop()
        self.node.destroy_node()
        self.client.destroy_node()
        self.sim.close()

    # -- calls --

    def call(self, name, data=None):
        request = SetBool.Request(data=data) if name == "enable" else Trigger.Request()
        future = self.services[name].call_async(request)
        self.wait_until(future.done, 5.0, f"the {name} service")
        return future.result()

    def diag(self, name="leg_driver: safety"):
        """The latest DiagnosticStatus of that name, or None."""
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == name:
                    return status
        return None

    def value(self, status, key):
        return next(kv.value for kv in status.values if kv.key == key)

    def wait_diag(self, predicate, what, timeout=3.0, name="leg_driver: safety"):
        return self.wait_until(
            lambda: (d := self.diag(name)) is not None and predicate(d) and d, timeout, what
        )

    def enable(self):
        self.wait_diag(
            lambda d: (
                not any(
                    kv.key.startswith("condition") and kv.value.startswith("ERROR")
                    for kv in d.values
                )
            ),
            "no error condition",
        )
        # on a busy machine (and with the simulator in this test process) a late frame can make
        # the first try see stale feedback (refused, as it must be); an operator would try again
        for _ in range(ENABLE_TRIES):
            response = self.call("enable", True)
            if response.success:
                return
            time.sleep(0.1)
        raise AssertionError(f"enable refused {ENABLE_TRIES} times: {response.message}")

    def measured(self):
        return np.array(
            self.wait_until(lambda: self.joint_states, 2.0, "joint_states")[-1].position
        )

    def send(self, points, names=LEG_NAMES):
        """Publish a JointTrajectory of (t, positions[, velocities]) rows."""
        msg = JointTrajectory(joint_names=list(names))
        for row in points:
            sec = int(row[0])
            point = JointTrajectoryPoint(
                positions=list(row[1]),
                time_from_start=Duration(sec=sec, nanosec=int(round((row[0] - sec) * 1e9))),
            )
            if len(row) > 2:
                point.velocities = list(row[2])
            msg.points.append(point)
        self.trajectory_pub.publish(msg)

    def move(self, goal, fraction=0.6):
        """Load and execute a linear move from the measured lengths to ``goal``; its duration."""
        start = self.measured()
        duration = max(
            float(np.max(np.abs(goal - start)))
            / (fraction * self.node.driver.config.velocity_max),
            0.1,
        )
        seen = len(self.status)
        self.send([(0.0, start), (duration, goal)])
        self.wait_until(
            lambda: (
                len(self.status) > seen
                and self.status[-1].status_list
                and self.status[-1].status_list[-1].status == GoalStatus.STATUS_ACCEPTED
            ),
            3.0,
            "accepted",
        )
        response = self.call("execute")
        assert response.success, response.message
        return duration

    def start_moving(self, offset, fraction=0.8, after=0.1):
        """Enable, start a move by ``offset`` (m, scalar or (24,)) and let it run ``after`` s."""
        self.enable()
        duration = self.move(self.measured() + offset, fraction=fraction)
        self.wait_until(lambda: self.goal_state() == GoalStatus.STATUS_EXECUTING, 2.0, "executing")
        time.sleep(after)
        return duration

    def goal_state(self):
        return (
            self.status[-1].status_list[-1].status
            if self.status and self.status[-1].status_list
            else None
        )

    def assert_holding(self):
        """The driver holds: mode hold, the setpoints stream unchanged, the actuators rest."""
        self.wait_diag(lambda d: self.value(d, "mode") == "hold", "mode hold")
        seen = len(self.setpoints)
        self.wait_until(lambda: len(self.setpoints) >= seen + 3, 2.0, "setpoints while holding")
        last = [np.array(m.position) for m in self.setpoints[-3:]]
        assert np.array_equal(last[0], last[1]) and np.array_equal(last[1], last[2])
        self.wait_until(
            lambda: not np.any(self.sim._bank.velocities), 1.0, "the actuators at rest"
        )


@pytest.fixture
def stack(context, config, wait_until):
    made = []

    def make(process=True, **params):
        made.append(Stack(context, config, wait_until, params, process))
        return made[-1]

    yield make
    for s in made:
        s.close()


def statics_at(config, lengths):
    """(24,) N, the core's leg forces at the FK of measured lengths (24,) m."""
    T = np.array(
        [
            forward_kinematics(config.sp(i), lengths[6 * i : 6 * i + 6]).T_bottom_top
            for i in range(4)
        ]
    )
    return leg_forces(config, compose(T)).reshape(24)


def test_the_driver_goal_states_are_the_goal_status_codes():
    """The driver spells the codes itself (it imports no ROS); the node publishes them as they
    are."""
    codes = {
        name.removeprefix("STATUS_"): getattr(GoalStatus, name)
        for name in dir(GoalStatus)
        if name.startswith("STATUS_")
    }
    assert codes == {state.name: state.value for state in GoalState}


def test_trajectory_reaches_the_goal_and_efforts_are_the_core_statics(
    stack, config, random_valid_stack, wait_until
):
    s = stack()
    s.enable()
    goal = chain_leg_lengths(config, random_valid_stack(np.random.default_rng(11))).reshape(24)
    duration = s.move(goal)
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_SUCCEEDED, duration + 2.0, "SUCCEEDED")
    assert (
        np.max(np.abs(np.array(s.joint_states[-1].position) - goal)) < 1e-4
    )  # within 0.1 mm at success
    wait_until(lambda: not np.any(s.joint_states[-1].velocity), 1.0, "the legs settled")
    seen = len(s.joint_states)
    wait_until(lambda: len(s.joint_states) >= seen + 20, 2.0, "20 joint states at the goal")
    final = s.joint_states[-20:]
    assert list(final[-1].name) == list(LEG_NAMES)
    for msg in final:
        assert np.max(np.abs(np.array(msg.position) - goal)) < 1e-4
        expected = statics_at(config, np.array(msg.position))
        assert np.max(np.abs(np.array(msg.effort) - expected)) < 5 * NOISE
    mean_effort = np.mean([m.effort for m in final], axis=0)
    assert (
        np.max(np.abs(mean_effort - statics_at(config, np.array(final[-1].position))))
        < 5 * NOISE / np.sqrt(20) + 1e-3
    )
    stamp = final[-1].header.stamp.sec + 1e-9 * final[-1].header.stamp.nanosec
    assert abs(stamp - time.time()) < 1.0  # stamped at CAN receive time, epoch clock
    bus = s.diag("leg_driver: can bus")
    assert (
        bus.message.startswith("bus load 33.5% of 1 Mbit/s at 100 Hz")
        and s.value(bus, "max_rate_hz") == "210.4"
    )


def test_a_silent_leg_stops_joint_states_rather_than_repeating_its_last_value(stack, wait_until):
    s = stack()
    wait_until(lambda: len(s.joint_states) >= 5, 2.0, "joint_states")
    s.sim.silence_feedback([3])
    time.sleep(0.1)  # what was already on its way
    seen = len(s.joint_states)
    time.sleep(0.3)
    assert len(s.joint_states) == seen, "a JointState was published with one leg's feedback gone"
    s.sim.silence_feedback([3], False)
    wait_until(lambda: len(s.joint_states) > seen, 2.0, "joint_states again once the leg reports")


def _silence_feedback(s):
    s.sim.silence_feedback([3])


def _silence_load_cells(s):
    s.sim.silence_load_cells([20])


def _bus_off(s):
    s.sim.inject_error_frame(P.ERR_BUSOFF)


def _error_passive(s):
    s.sim.inject_error_frame(P.ERR_CRTL, P.CRTL_TX_PASSIVE)


def _tx_full(s):
    s.bus.fill_tx_buffer()


def _actuator_fault(s):
    s.sim.fault_actuator([9], Fault.OVERCURRENT)


def _stick(s):
    s.sim.stick([14])


@pytest.mark.parametrize(
    "inject, params, diagnostic",
    [
        (_silence_feedback, {}, "feedback of sp0_leg3, sp0_leg4, sp0_leg5 is"),
        (_silence_load_cells, {}, "load-cell data of sp3_leg0, sp3_leg1, sp3_leg2 is"),
        (_bus_off, {}, "CAN controller error: bus-off"),
        (_error_passive, {}, "CAN controller error: controller; controller: tx error-passive"),
        (
            _tx_full,
            {},
            "CAN transmit failed in 3 consecutive cycles "
            "(Failed to transmit: No buffer space available",
        ),
        (_actuator_fault, {}, "actuators sp1_leg3 are fault (overcurrent), expected enabled"),
        (_stick, {}, "path tolerance: sp2_leg2 is 5."),
        (_stick, {"path_tolerance": 0.05}, "execution timeout: still short of the goal"),
    ],
    ids=[
        "stale-feedback",
        "stale-load-cell",
        "bus-off",
        "error-passive",
        "tx-buffer-full",
        "actuator-fault",
        "path-tolerance",
        "execution-timeout",
    ],
)
def test_each_fault_aborts_and_holds_with_its_diagnostic(
    stack, wait_until, inject, params, diagnostic
):
    s = stack(process=False, **params)  # assert_holding reads the simulator's bank
    duration = s.start_moving(0.01 * np.where(np.arange(24) % 2, 1, -1), after=0.15)
    inject(s)
    d = s.wait_diag(lambda d: diagnostic in d.message, diagnostic, timeout=duration + 2.0)
    assert d.level == b"\x02" and "(latched: enable to re-arm)" in d.message
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_ABORTED, 2.0, "ABORTED")
    if (
        inject is _tx_full
    ):  # nothing reaches the bus: the actuators quick-stop on the missing heartbeat
        wait_until(
            lambda: np.all(s.sim.states()[1] == Fault.HEARTBEAT_TIMEOUT),
            1.0,
            "device-side quick stop",
        )
        wait_until(lambda: not np.any(s.sim._bank.velocities), 1.0, "the actuators at rest")
        s.wait_diag(lambda d: s.value(d, "mode") == "hold", "the driver holding")
        s.bus.fill_tx_buffer(False)
        # the quick-stopped actuators do not block the explicit enable that re-arms them
        wait_until(
            lambda: s.call("enable", True).success, 2.0, "an explicit enable re-arms the actuators"
        )
        wait_until(
            lambda: np.all(s.sim.states()[0] == ActuatorState.ENABLED),
            1.0,
            "actuators enabled again",
        )
    else:
        s.assert_holding()
    refused = s.call("execute")
    assert not refused.success


def test_load_cell_overload_quick_stops(stack, wait_until):
    s = stack(process=False)  # the simulator's bank is read
    s.start_moving(0.015)
    s.sim.spike_load_cell([7], 950.0)
    d = s.wait_diag(lambda d: "quick stop" in d.message, "the quick stop")
    assert (
        d.level == b"\x02"
        and "load cell of sp1_leg1 reads" in d.message
        and "beyond the limit +-889.644 N" in d.message
    )
    assert s.value(d, "mode") == "quick_stopped"
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_ABORTED, 2.0, "ABORTED")
    wait_until(
        lambda: np.all(s.sim.states()[0] == ActuatorState.QUICK_STOP),
        1.0,
        "actuators quick-stopped",
    )
    wait_until(lambda: not np.any(s.sim._bank.velocities), 1.0, "the actuators at rest")
    assert not s.call("enable", True).success  # still overloaded: refused with the reason
    s.sim.spike_load_cell([7], 0.0)
    wait_until(lambda: s.call("enable", True).success, 2.0, "re-enable once the load is gone")


def test_no_automatic_re_enable_after_the_fault_clears(stack, wait_until):
    s = stack()
    s.enable()
    s.sim.silence_feedback([0])
    s.wait_diag(lambda d: d.level == b"\x02", "the fault")
    s.sim.silence_feedback([0], False)
    time.sleep(0.3)  # the feedback is fresh again ...
    d = s.diag()
    assert (
        "latched" in d.message and s.value(d, "mode") == "hold"
    )  # ... and the driver still holds
    s.send([(0.0, s.measured()), (0.5, s.measured() + 0.002)])
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_ACCEPTED, 2.0, "accepted")
    refused = s.call("execute")
    assert not refused.success and "call enable to re-arm" in refused.message
    s.enable()
    assert s.call("execute").success


LATCHED = rclpy.qos.QoSProfile(depth=1, durability=rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL)
LOCKS = "leg_driver: locked legs"


def lock_request(names, positions=()):
    return JointState(name=list(names), position=[float(p) for p in positions])


def test_legs_are_locked_by_topic_bad_requests_are_refused_and_a_locked_leg_is_kept(
    stack, wait_until
):
    s = stack()
    locked: list[JointState] = []
    s.client.create_subscription(JointState, "/leg_driver/locked_legs", locked.append, LATCHED)
    wait_until(lambda: locked, 3.0, "the latched set of locked legs")
    assert list(locked[-1].name) == [] and list(locked[-1].position) == []
    requests = s.client.create_publisher(JointState, "/leg_driver/lock_request", 10)
    wait_until(lambda: requests.get_subscription_count() > 0, 5.0, "the lock subscription")
    for names, positions, reason in [
        (["sp1_leg9"], [], "lock request refused: unknown joint 'sp1_leg9'"),
        (["sp1_leg3", "sp1_leg3"], [], "joint 'sp1_leg3' appears twice in the lock request"),
        (["sp1_leg3"], [0.6], "lock of sp1_leg3 0.600000 m is outside the stroke [0.38044, "),
        (["sp1_leg3", "sp1_leg4"], [0.48], "position has 1 values for 2 names"),
    ]:
        requests.publish(lock_request(names, positions))
        d = s.wait_diag(lambda d, r=reason: r in d.message, reason, name=LOCKS)
        assert d.level == b"\x01" and s.value(d, "last request").startswith("lock request refused")
    assert s.node.driver.running and len(locked) == 1  # nothing changed

    s.enable()
    requests.publish(lock_request(["sp1_leg3"], [float("nan")]))
    msg = wait_until(
        lambda: list(locked[-1].name) == ["sp1_leg3"] and locked[-1], 3.0, "sp1_leg3 locked"
    )
    held = msg.position[0]
    here = s.measured()
    assert held == pytest.approx(here[9], abs=1e-6)
    d = s.wait_diag(lambda d: d.message.startswith("degraded: 1 locked"), "degraded", name=LOCKS)
    assert d.level == b"\x01" and s.value(d, "sp1_leg3") == f"{held:.6f}"
    assert d.message == f"degraded: 1 locked: sp1_leg3 at {held:.6f} m"
    late: list[JointState] = []  # a late subscriber gets the set (latched)
    s.client.create_subscription(JointState, "/leg_driver/locked_legs", late.append, LATCHED)
    wait_until(lambda: late and list(late[-1].name) == ["sp1_leg3"], 3.0, "the latched set")

    # a trajectory that moves the locked leg is rejected, naming it
    s.send([(0.0, here), (0.5, here + 0.003)])
    d = s.wait_diag(
        lambda d: "the locked leg sp1_leg3" in d.message,
        "the rejection",
        name="leg_driver: trajectory",
    )
    assert d.message.startswith("trajectory rejected: point 1: the locked leg sp1_leg3 is at")
    # one that keeps it at its held length runs
    start, goal = here.copy(), here + 0.003
    start[9] = goal[9] = held
    seen = len(s.status)
    s.send([(0.0, start), (0.5, goal)])
    wait_until(
        lambda: len(s.status) > seen and s.goal_state() == GoalStatus.STATUS_ACCEPTED,
        3.0,
        "accepted",
    )
    assert s.call("execute").success
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_SUCCEEDED, 3.0, "SUCCEEDED")

    # an empty request unlocks every leg (it reports ENABLED and tracks)
    requests.publish(lock_request([]))
    wait_until(lambda: list(locked[-1].name) == [], 3.0, "unlocked")
    d = s.wait_diag(lambda d: d.message == "none locked", "none locked", name=LOCKS)
    assert d.level == b"\x00"


def test_stop_service_brakes_and_holds_the_measured_position(stack, wait_until):
    s = stack(process=False)  # assert_holding reads the simulator's bank
    s.start_moving(0.02, fraction=0.9, after=0.3)
    response = s.call("stop")
    assert response.success and "braking" in response.message
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_CANCELED, 2.0, "CANCELED")
    s.assert_holding()
    held = np.array(s.setpoints[-1].position)
    assert np.max(np.abs(s.measured() - held)) < 1e-5  # holding where the legs are


def test_malformed_trajectories_are_rejected_with_reasons_and_the_node_lives(stack, wait_until):
    s = stack()
    s.enable()
    here = s.measured()
    bad = [
        (
            [(0.0, here), (1.0, here)],
            LEG_NAMES[:23],
            "joint_names lacks 1 of the 24 legs: sp3_leg5",
        ),
        ([], LEG_NAMES, "no points"),
        (
            [(0.0, here), (0.0, here)],
            LEG_NAMES,
            "point 1: time_from_start 0.0 s does not increase strictly",
        ),
        (
            [(0.0, here), (1.0, np.where(np.arange(24) == 2, np.nan, here))],
            LEG_NAMES,
            "point 1: positions of sp0_leg2 is nan",
        ),
        (
            [(0.0, here), (1.0, np.full(24, 0.6))],
            LEG_NAMES,
            "point 1: position of sp0_leg0 0.600000 m is outside",
        ),
        (
            [(0.0, here), (0.2, here + 0.02)],
            LEG_NAMES,
            "moves at 0.1 m/s, above velocity_max 0.025 m/s",
        ),
        (
            [(0.0, here, np.zeros(24)), (1.0, here + 0.01, np.full(24, 0.01))],
            LEG_NAMES,
            "must end at rest",
        ),
        ([(0.0, here + 0.003), (1.0, here + 0.005)], LEG_NAMES, "start_tolerance 1 mm"),
    ]
    logged, log = [], s.node._log
    s.node._log = lambda level, text: (logged.append(text), log(level, text))
    for points, names, reason in bad:
        s.send(points, names)
        if reason.startswith("start_tolerance"):  # only the execute call can compare with the legs
            wait_until(lambda: s.goal_state() == GoalStatus.STATUS_ACCEPTED, 2.0, "accepted")
            response = s.call("execute")
            assert not response.success and reason in response.message
        s.wait_diag(
            lambda d, reason=reason: reason in d.message and d.level == b"\x01",
            reason,
            name="leg_driver: trajectory",
        )
        wait_until(
            lambda reason=reason: any(reason in text for text in logged), 2.0, f"{reason} logged"
        )
    time.sleep(0.2)  # a second log line of any of them would be in by now
    for _, _, reason in bad:
        assert sum(reason in text for text in logged) == 1, (
            reason,
            logged,
        )  # logged once, not twice
    msg = JointTrajectory(
        joint_names=list(LEG_NAMES),
        points=[
            JointTrajectoryPoint(
                positions=list(here), time_from_start=Duration(nanosec=2_000_000_000)
            )
        ],
    )
    s.trajectory_pub.publish(msg)
    s.wait_diag(
        lambda d: "time_from_start.nanosec 2000000000 is not below 1e9" in d.message,
        "nanosec",
        name="leg_driver: trajectory",
    )
    sent = np.array([m.position for m in s.setpoints])
    assert np.all((sent > 0.38044) & (sent < 0.580434))  # nothing of the above reached the legs
    s.move(here + 0.003)  # the node is alive and executes a good trajectory
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_SUCCEEDED, 3.0, "SUCCEEDED")


def test_parameters_are_validated_on_declare_and_set(stack, context):
    s = stack()
    result = s.node.set_parameters([Parameter("rate_hz", value=250.0)])[0]
    assert not result.successful and "rate_hz: 250.0 Hz refused: bus load 83.1%" in result.reason
    result = s.node.set_parameters([Parameter("channel", value="can0")])[0]
    assert not result.successful and "cannot change while running" in result.reason
    assert not s.node.set_parameters([Parameter("goal_tolerance", value=-1.0)])[0].successful
    assert s.node.set_parameters([Parameter("rate_hz", value=200.0)])[0].successful
    assert s.node.driver.config.rate_hz == 200.0
    with pytest.raises(
        rclpy.exceptions.InvalidParameterValueException, match="rate_hz: 400.0 Hz refused"
    ):
        LegDriverNode(context=context, parameter_overrides=[Parameter("rate_hz", value=400.0)])


def test_the_table_is_declared_and_described(stack):
    node = stack(process=False).node
    rclpy_own = {"use_sim_time", "start_type_description_service"}
    assert set(node.list_parameters([], 0).names) - rclpy_own == set(PARAMETERS.names)
    channel, bitrate, rate, period = node.describe_parameters(
        ["channel", "bitrate", "rate_hz", "diagnostics_period"]
    )
    assert channel.read_only and bitrate.read_only and not rate.read_only
    assert (bitrate.integer_range[0].from_value, bitrate.integer_range[0].to_value) == (
        10_000,
        1_000_000,
    )
    assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == (
        0.0,
        1000.0,
    )
    assert (
        period.description.endswith("[s]")
        and period.additional_constraints == "must lie in [0.01, 3600] s"
    )


def _raw_trajectory(points) -> JointTrajectory:
    """A JointTrajectory of (sec, nanosec, positions) rows, the 24 legs in flat order."""
    return JointTrajectory(
        joint_names=list(LEG_NAMES),
        points=[
            JointTrajectoryPoint(positions=list(p), time_from_start=Duration(sec=sec, nanosec=ns))
            for sec, ns, p in points
        ],
    )


def test_one_trajectory_ending_at_2_pow_31_s_is_rejected_and_the_driver_lives(stack, wait_until):
    """It made the validation allocate without bound: MemoryError, the driver exited 1."""
    s = stack()
    s.enable()
    here = s.measured()
    s.trajectory_pub.publish(_raw_trajectory([(0, 0, here), (2**31 - 1, 0, here)]))
    s.wait_diag(
        lambda d: "beyond trajectory_duration_max 600 s" in d.message,
        "the duration rejection",
        name="leg_driver: trajectory",
    )
    assert s.node.driver.running
    s.move(here + 0.002)
    wait_until(lambda: s.goal_state() == GoalStatus.STATUS_SUCCEEDED, 3.0, "SUCCEEDED")


PUBLISHER = """
import sys
import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.nodes.common import STATE_QOS

def trajectory(rows):
    return JointTrajectory(joint_names=list(LEG_NAMES), points=[
        JointTrajectoryPoint(positions=[0.48] * 24, time_from_start=Duration(sec=sec, nanosec=ns))
        for sec, ns in rows])

rclpy.init()
node = rclpy.create_node("flood")
pub = node.create_publisher(JointTrajectory, "/leg_driver/trajectory", STATE_QOS)
messages = [
    trajectory([(0, 0), (5000, 0)]),
    trajectory([(0, 1000 * (k + 1)) for k in range(10_000)]),
]
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.05)
print("ready", flush=True)
sys.stdin.readline()
for msg in messages:
    pub.publish(msg)
print("sent", flush=True)
sys.stdin.readline()
"""


def test_long_and_huge_trajectories_during_a_motion_neither_stall_nor_replace_it(
    stack, wait_until
):
    """A 5000 s or 1e5-point trajectory sent mid-motion (by another process, as a user would)
    froze the loop ~2 s (heartbeat-loss quick stop, motion ABORTED) and was then ACCEPTED in
    its place. Here 1e4 points (2.2 MB): rclpy's take of the bytes holds the GIL ~3 ms a MB,
    so a 20 MB message still costs a staleness stop (msg_docs/leg_driver.md)."""
    s = stack()
    flood = subprocess.Popen(
        [sys.executable, "-c", PUBLISHER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert flood.stdout.readline().strip() == "ready"
        duration = s.start_moving(0.03, fraction=0.8)
        running = bytes(s.status[-1].status_list[-1].goal_info.goal_id.uuid)
        flood.stdin.write("go\n")
        flood.stdin.flush()
        assert flood.stdout.readline().strip() == "sent"
        wait_until(
            lambda: (
                "busy executing another" in s.node.driver.snapshot().last_rejection
                or "not read" in s.node.driver.snapshot().last_rejection
            ),
            5.0,
            "the rejections",
        )
        wait_until(
            lambda: s.goal_state() == GoalStatus.STATUS_SUCCEEDED,
            duration + 3.0,
            "the motion SUCCEEDED",
        )
    finally:
        flood.communicate("\n", timeout=10.0)
    assert bytes(s.status[-1].status_list[-1].goal_info.goal_id.uuid) == running
    assert s.node.driver.snapshot().latch is None


def test_the_longest_accepted_trajectory_is_validated_without_a_staleness_stop(stack, wait_until):
    """In hold, 1000 s and 1e5-point trajectories caused staleness stops of 93 ms and 33 ms."""
    s = stack()
    s.enable()
    here = s.measured()
    limit = s.node.driver.config.trajectory_points_max
    end = s.node.driver.config.trajectory_duration_max
    rows = [
        (int(t), int(round((t - int(t)) * 1e9)), here + 0.001 * np.sin(t / end * np.pi))
        for t in np.linspace(end / limit, end, limit)
    ]
    seen = len(s.status)
    s.trajectory_pub.publish(_raw_trajectory(rows))
    wait_until(
        lambda: len(s.status) > seen and s.goal_state() == GoalStatus.STATUS_ACCEPTED,
        20.0,
        "accepted",
    )
    snap = s.node.driver.snapshot()
    assert snap.latch is None and snap.mode.value == "hold", snap.message


@pytest.mark.parametrize(
    "name, value, reason",
    [
        ("publish_rate_hz", 1e-12, r"publish_rate_hz: must lie in \[1, rate_hz = 100\] Hz"),
        ("publish_rate_hz", 1e5, r"publish_rate_hz: must lie in \[1, rate_hz = 100\] Hz"),
        ("diagnostics_period", 1e12, r"diagnostics_period: must lie in \[0.01, 3600\] s"),
        (
            "trajectory_points_max",
            10**6,
            r"trajectory_points_max: expected an integer in \[2, 10000\]",
        ),
        ("trajectory_duration_max", 1e9, "trajectory_duration_max: at most 3600 s"),
    ],
)
def test_timer_and_size_parameters_that_would_crash_or_starve_the_node_are_refused(
    stack, name, value, reason
):
    """publish_rate_hz 1e-12 overflowed the timer's int64 ns and killed the driver; 1e5 starved
    the control loop into a staleness stop within 5 s."""
    s = stack()
    result = s.node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and re.search(reason, result.reason), result.reason
    assert s.node.driver.running


JOINTS = st.one_of(
    st.permutations(LEG_NAMES).map(list),
    st.lists(
        st.sampled_from(list(LEG_NAMES) + ["elbow", "", "sp4_leg0", "sp0_leg6"]), max_size=26
    ),
)
VALUES = st.one_of(
    st.floats(0.37, 0.59), st.floats(allow_nan=True, allow_infinity=True), st.just(0.48)
)
POINT = st.fixed_dictionaries(
    {
        "sec": st.one_of(st.integers(0, 3), st.integers(-(2**31), 2**31 - 1)),
        "nanosec": st.one_of(st.integers(0, 999_999_999), st.integers(0, 2**32 - 1)),
        "positions": st.one_of(
            st.lists(VALUES, min_size=24, max_size=24), st.lists(VALUES, max_size=30)
        ),
        "velocities": st.one_of(
            st.just([]),
            st.lists(st.floats(-0.03, 0.03), min_size=24, max_size=24),
            st.lists(st.floats(allow_nan=True), max_size=30),
        ),
        "accelerations": st.one_of(
            st.just([]), st.lists(st.floats(-1, 1), min_size=24, max_size=24)
        ),
    }
)
TRAJECTORY = st.tuples(JOINTS, st.one_of(st.lists(POINT, max_size=6), st.integers(2001, 2100)))


def _breaks_a_limit(msg: JointTrajectory, config) -> str | None:
    """Independently of the driver: why this message must not be accepted, or None."""
    if (
        sorted(msg.joint_names) != sorted(LEG_NAMES)
        or not 1 <= len(msg.points) <= config.trajectory_points_max
    ):
        return "joints or point count"
    times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
    if (
        any(p.time_from_start.nanosec >= 1e9 for p in msg.points)
        or times[0] < 0
        or times[-1] <= 0
        or times[-1] > config.trajectory_duration_max
        or any(b <= a for a, b in zip(times, times[1:]))
    ):
        return "times"
    for p in msg.points:
        x = np.asarray(p.positions)
        if (
            x.shape != (24,)
            or not np.all(np.isfinite(x))
            or np.any(x < config.length_min - 1e-6)
            or np.any(x > config.length_max + 1e-6)
        ):
            return "positions"
        if len(p.velocities) and (
            not np.all(np.isfinite(p.velocities))
            or np.max(np.abs(p.velocities)) > config.velocity_max
        ):
            return "velocities"
    return None


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(case=TRAJECTORY)
def test_fuzzed_trajectories_never_kill_stall_or_slip_past_the_driver(stack_once, case):
    """Malformed input fuzz: names, lengths, times, NaN and sizes. The node lives, no accepted
    trajectory breaks a limit, and no control cycle overruns its period."""
    s = stack_once
    names, points = case
    if isinstance(points, int):  # too many points: 2001..2100 copies of a valid one
        points = [
            {
                "sec": 0,
                "nanosec": 1000 * (k + 1),
                "positions": [0.48] * 24,
                "velocities": [],
                "accelerations": [],
            }
            for k in range(points)
        ]
    msg = JointTrajectory(
        joint_names=names,
        points=[
            JointTrajectoryPoint(
                positions=p["positions"],
                velocities=p["velocities"],
                accelerations=p["accelerations"],
                time_from_start=Duration(sec=p["sec"], nanosec=p["nanosec"]),
            )
            for p in points
        ],
    )
    driver = s.node.driver
    overruns, revision = driver.timing().overruns, driver.snapshot().revision
    s.node._on_trajectory(
        serialize_message(msg)
    )  # the subscription's callback, as the executor calls it
    snap = s.wait_until(
        lambda: driver.snapshot().revision > revision and driver.snapshot(), 5.0, "an answer"
    )
    assert driver.running
    accepted = (
        snap.loaded
        and snap.goals
        and snap.goals[-1].state.name == "ACCEPTED"
        and not snap.last_rejection
    )
    if accepted:
        assert _breaks_a_limit(msg, driver.config) is None, snap.goals[-1].text
    assert driver.timing().overruns == overruns


@pytest.fixture(scope="module")
def stack_once(context, config, wait_until):
    """One stack for every example: a new node per example would dominate the run."""
    s = Stack(context, config, wait_until, {}, process=True)
    yield s
    s.close()
