"""The simulated robot under the state node, in process, for the state node's stack tests
(imported by test_state_*_stack.py): a simulator process with the test's SimConfig on an
``ipc`` channel of its own, the leg_driver node on that bus, the state node, and the
probe's publishers, clients and inboxes of the topics they need. Every wait is bounded.
"""

from __future__ import annotations

import time
import uuid

import can
import numpy as np
from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_harness import RosHarness
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.nodes.common import LATCHED_QOS, STATE_QOS, BackgroundSpinner
from assembler_ros.nodes.leg_driver import LegDriverNode
from assembler_ros.nodes.state import StateNode
from assembler_ros.sim.process import SimProcess
from assembler_ros.sim.simulator import SimConfig

WAIT = 5.0  # s for a service answer or the first message of a topic
READY = 20.0  # s for the stack to report healthy load cells (a loaded 2-core machine)
ENABLE_TRIES = 3  # a late frame on a busy machine can make an enable see stale feedback
SPEED = 0.6  # of the legs' velocity_max, a motion's speed


def single_threaded_harness():
    """A RosHarness spun by one thread, as the nodes' main() spin them (a generator for a
    module fixture named ``harness``). rclpy's multi-threaded executor polls without
    waiting while a mutually exclusive group is busy, and with the state node's one group
    busy at every joint state that takes the GIL from it: 50 to 300 ms per message here."""
    h = RosHarness()
    try:
        h._spinner.stop()
        h.executor = SingleThreadedExecutor(context=h.context)
        for node in h._nodes:
            h.executor.add_node(node)
        h._spinner = BackgroundSpinner(h.executor, "state_harness").start()
        yield h
    finally:
        h.close()


class SimStack:
    """Simulator process (``settings``) + leg_driver + state node in ``harness``'s context;
    ``state_params``: parameter overrides of the state node."""

    def __init__(self, harness, assembler, settings: SimConfig, **state_params):
        self.harness = harness
        channel = f"state-{uuid.uuid4().hex[:8]}"
        self.bus = can.Bus(interface="ipc", channel=channel)
        self.sim = SimProcess(channel, assembler, settings)
        self.driver = harness.add(
            LegDriverNode(
                bus=self.bus,
                context=harness.context,
                parameter_overrides=[Parameter("channel", value=channel)],
            )
        )
        self.state = harness.add(
            StateNode(
                context=harness.context,
                parameter_overrides=[Parameter(k, value=v) for k, v in state_params.items()],
            )
        )
        probe = harness.probe
        self.joint_states = harness.inbox(JointState, "/joint_states", STATE_QOS)
        self.residuals = harness.inbox(JointState, "/state/leg_force_residuals", STATE_QOS)
        self.diagnostics = harness.inbox(DiagnosticArray, "/diagnostics", STATE_QOS)
        self.stops = harness.inbox(String, "/leg_driver/stop_request", STATE_QOS)
        self.status = harness.inbox(GoalStatusArray, "/leg_driver/status", LATCHED_QOS)
        self.trajectory = probe.create_publisher(
            JointTrajectory, "/leg_driver/trajectory", STATE_QOS
        )

    def close(self) -> None:
        self.driver.shutdown()
        self.sim.close()

    @classmethod
    def running(cls, harness, assembler, settings: SimConfig, **state_params):
        """A started stack reporting on its load cells (a generator for a fixture: closed
        after the last yield)."""
        s = cls(harness, assembler, settings, **state_params)
        try:
            s.wait_healthy()
            yield s
        finally:
            s.close()

    # -- waiting on what the nodes publish --

    def latest(self, name: str) -> DiagnosticStatus | None:
        for array in reversed(self.diagnostics.messages):
            for s in array.status:
                if s.name == name:
                    return s
        return None

    def wait_report(self, name: str, predicate, timeout: float, what: str, start: int = 0):
        """(monotonic s when it arrived, the first ``name`` entry from index ``start`` on
        satisfying ``predicate``)."""
        deadline = time.monotonic() + timeout
        seen = start
        while True:
            messages = self.diagnostics.messages
            for array in messages[seen:]:
                for s in array.status:
                    if s.name == name and predicate(s):
                        return time.monotonic(), s
            seen = len(messages)
            if time.monotonic() > deadline:
                last = self.latest(name)
                raise AssertionError(
                    f"timed out after {timeout} s waiting for {what}; last {name}: "
                    f"{last.message if last else None}"
                )
            time.sleep(0.005)

    def wait_healthy(self) -> None:
        """Joint states flowing and the state node reporting on its load cells."""
        self.joint_states.wait_for(lambda m: True, READY, "joint states")
        self.wait_report("state: load cells", lambda s: True, READY, "a load-cell report")

    def residuals_at_rest(self, count: int) -> np.ndarray:
        """(count, 24) N, the next ``count`` residual messages."""
        start = len(self.residuals.messages)
        self.residuals.wait_for(
            lambda m: True, WAIT + count * 0.05, "residuals", start + count - 1
        )
        return np.array([m.effort for m in self.residuals.messages[start : start + count]])

    def calibrate(self, timeout: float) -> DiagnosticStatus:
        seen = len(self.diagnostics.messages)
        answer = self.call(Trigger, "/state/calibrate_load_cells", Trigger.Request())
        assert answer.success, answer.message
        return self.wait_report(
            "state: load-cell calibration",
            lambda s: s.message.startswith("offsets from"),
            timeout,
            "the calibration",
            seen,
        )[1]

    # -- the driver --

    def call(self, srv_type, name: str, request):
        return self.harness.call(srv_type, name, request, WAIT)

    def enable(self) -> None:
        for _ in range(ENABLE_TRIES):
            answer = self.call(SetBool, "/leg_driver/enable", SetBool.Request(data=True))
            if answer.success:
                return
            time.sleep(0.1)
        raise AssertionError(f"enable refused {ENABLE_TRIES} times: {answer.message}")

    def measured(self) -> np.ndarray:
        return np.array(self.joint_states.wait_for(lambda m: True, WAIT, "joint states").position)

    def goal_state(self) -> int | None:
        status = self.status.messages
        if status and status[-1].status_list:
            return status[-1].status_list[-1].status
        return None

    def start_motion(self, goal: np.ndarray) -> float:
        """Load and execute a linear leg move from the measured lengths to ``goal`` (24,) m;
        its duration (s)."""
        start = np.array(self.joint_states.messages[-1].position)
        duration = max(
            float(np.max(np.abs(goal - start))) / (SPEED * self.driver.driver.config.velocity_max),
            0.5,
        )
        sec = int(duration)
        msg = JointTrajectory(joint_names=list(LEG_NAMES))
        msg.points = [
            JointTrajectoryPoint(positions=start.tolist(), time_from_start=Duration()),
            JointTrajectoryPoint(
                positions=np.asarray(goal, dtype=float).tolist(),
                time_from_start=Duration(sec=sec, nanosec=int((duration - sec) * 1e9)),
            ),
        ]
        seen = len(self.status.messages)
        self.trajectory.publish(msg)
        self.status.wait_for(
            lambda m: (
                bool(m.status_list) and m.status_list[-1].status == GoalStatus.STATUS_ACCEPTED
            ),
            WAIT,
            "the trajectory accepted",
            seen,
        )
        answer = self.call(Trigger, "/leg_driver/execute", Trigger.Request())
        assert answer.success, answer.message
        return duration

    def wait_goal_end(self, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = self.goal_state()
            if state in (
                GoalStatus.STATUS_SUCCEEDED,
                GoalStatus.STATUS_CANCELED,
                GoalStatus.STATUS_ABORTED,
            ):
                return state
            time.sleep(0.01)
        raise AssertionError(f"the motion did not end within {timeout} s")

    def move(self, goal: np.ndarray) -> None:
        """A motion to ``goal`` that must succeed, and the robot settled after it."""
        duration = self.start_motion(goal)
        assert self.wait_goal_end(duration + 5.0) == GoalStatus.STATUS_SUCCEEDED
