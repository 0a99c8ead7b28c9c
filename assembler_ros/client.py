"""A small client for the stack's services and topics (no ``ros2`` CLI here).

:class:`StackClient` wraps one rclpy node spun on a background thread: the planner's
services, the leg driver's trajectory, execute / stop / enable, and the latest measured
state. Every wait is bounded and a failure raises :class:`StackError` with the reason the
stack gave (the planner's and leg driver's reasons come on /diagnostics).

``assembler_client`` is its command line (msg_docs/stack.md, "The client"), e.g.::

    assembler_client plan-pose --goal 0.2104 -1.1687 0.4985 3.1416 0 0
    # without --start, plan-trajectory starts from the measured pose
    assembler_client plan-trajectory --goal 0.2104 -1.1687 0.4985 3.1416 0 0
    assembler_client enable && assembler_client send && assembler_client execute
    assembler_client echo state/end_effector --count 3

Where ROS is installed from apt the same calls work with ``ros2 service call`` (see
msg_docs/stack.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import threading
import time
import uuid
from typing import Any, Callable

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import InertiaStamped, PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from assembler_ros.core.checks import finite_array
from assembler_ros.core.transforms import taa_to_transform, transform_to_taa
from assembler_ros.nodes import conversions
from assembler_ros.nodes.common import LATCHED_QOS, STATE_QOS, BackgroundSpinner
from assembler_ros.nodes.conversions import pose_stamped_to_transform

SERVICE_TIMEOUT = 120.0  # s: a trust-region plan can take a few seconds, a busy machine more
READY_TIMEOUT = 30.0  # s for every node to come up
REASON_WAIT = 2.0  # s for the /diagnostics report that explains a result
TRIGGER_TIMEOUT = 10.0  # s for the leg driver to answer enable/execute/stop (enable waits on CAN)
ACCEPT_TIMEOUT = 5.0  # s for the leg driver to accept or reject a published trajectory
ACCEPT_POLL = 0.02  # s between looks at /leg_driver/status for the new goal
MOVE_OVERRUN = 1.1  # x a motion's planned duration it may take to end (a late cycle slows it) ...
MOVE_MARGIN = 10.0  # s ... plus this
MOVE_ATTEMPTS = 3  # motions tried after safety stops (a loaded machine's late frames)
IDENTIFY_HOLD = 2.5  # s held still at each identification pose (the state node's settle + hold)
GOAL_ENDS = {
    GoalStatus.STATUS_SUCCEEDED: "SUCCEEDED",
    GoalStatus.STATUS_CANCELED: "CANCELED",
    GoalStatus.STATUS_ABORTED: "ABORTED",
}
PLATES_TOPIC = "/state/plates"  # measured plate poses (state node)
PLANNED_PLATES_TOPIC = "/planner/plates"  # latched plate poses of the last plan
PLANNED_TRAJECTORY_TOPIC = "/planner/joint_trajectory"  # latched leg trajectory of the last plan
LOCKED_LEGS_TOPIC = "/leg_driver/locked_legs"  # latched: the legs the driver holds locked
PAYLOAD_ESTIMATE_TOPIC = "/state/payload_estimate"  # latched: the identified payload
#: the state node's Trigger services: load-cell calibration and the identification session
STATE_TRIGGERS = {
    "calibrate": "/state/calibrate_load_cells",
    "identify-start": "/state/identify_payload/start",
    "identify-finish": "/state/identify_payload/finish",
}


class StackError(RuntimeError):
    """The stack refused, failed or did not answer; the text says which and why."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """A planner answer: (K, 4, 4) end-effector poses in base_link, and the planner's report
    (its /diagnostics message and key/values: status, max_force_N, solve or planning time)."""

    T_base_ee: np.ndarray
    message: str
    values: dict[str, str]
    round_trip: float  # s, request to response


class _Latest:
    """The last message of a topic and when it arrived (time.monotonic)."""

    def __init__(self) -> None:
        self.msg: Any = None
        self.stamp = -math.inf
        self.count = 0
        self._cv = threading.Condition()

    def __call__(self, msg: Any) -> None:
        with self._cv:
            self.msg, self.stamp, self.count = msg, time.monotonic(), self.count + 1
            self._cv.notify_all()

    def wait(
        self,
        after: float,
        timeout: float,
        what: str,
        predicate: Callable[[Any], bool] = lambda m: True,
    ) -> Any:
        """The first message that arrived after ``after`` and satisfies ``predicate``."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while not (self.stamp > after and predicate(self.msg)):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise StackError(f"no {what} within {timeout:g} s")
                self._cv.wait(left)
            return self.msg


class JointStateLog:
    """Every /joint_states message as one JSON line (the format ``assembler identify``
    reads, msg_docs/payload_id.md): ``t`` (s, the header stamp), ``name``,
    ``position`` (m), ``effort`` (N)."""

    def __init__(self, path: str) -> None:
        self._file = open(path, "w")
        self._lock = threading.Lock()
        self.count = 0

    def __call__(self, msg: JointState) -> None:
        row = {
            "t": msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
            "name": list(msg.name),
            "position": list(msg.position),
            "effort": list(msg.effort),
        }
        with self._lock:
            if not self._file.closed:
                self._file.write(json.dumps(row) + "\n")
                self.count += 1

    def close(self) -> None:
        with self._lock:
            self._file.close()


class StackClient:
    """Client of the planner (``/planner/...``), leg driver (``/leg_driver/...``) and state
    node."""

    def __init__(
        self,
        name: str = "assembler_client",
        context: rclpy.Context | None = None,
        state_topics: bool = True,
    ) -> None:
        """``state_topics`` False leaves out the /joint_states, /state/plates and
        /state/end_effector subscriptions (their latest stay None): for a measuring client
        whose process must not spend its time on 100 Hz topics it does not read."""
        self.context = context or rclpy.Context()
        if not self.context.ok():
            # no rclpy signal handlers: Ctrl-C stays a KeyboardInterrupt for the caller
            rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.context)
        n = self.node
        self.joint_states, self.plates, self.end_effector = _Latest(), _Latest(), _Latest()
        self.planned_plates, self.planned_trajectory, self.driver_status = (
            _Latest(),
            _Latest(),
            _Latest(),
        )
        self._diagnostics: dict[str, _Latest] = {}
        self._diag_lock = threading.Lock()
        if state_topics:
            n.create_subscription(JointState, "/joint_states", self.joint_states, STATE_QOS)
            n.create_subscription(PoseArray, PLATES_TOPIC, self.plates, STATE_QOS)
            n.create_subscription(PoseStamped, "/state/end_effector", self.end_effector, STATE_QOS)
        n.create_subscription(PoseArray, PLANNED_PLATES_TOPIC, self.planned_plates, LATCHED_QOS)
        n.create_subscription(
            JointTrajectory, PLANNED_TRAJECTORY_TOPIC, self.planned_trajectory, LATCHED_QOS
        )
        n.create_subscription(
            GoalStatusArray, "/leg_driver/status", self.driver_status, LATCHED_QOS
        )
        self.locked_legs = _Latest()
        n.create_subscription(JointState, LOCKED_LEGS_TOPIC, self.locked_legs, LATCHED_QOS)
        self._lock_pub = n.create_publisher(JointState, "/leg_driver/lock_request", STATE_QOS)
        self.payload_estimate = _Latest()
        n.create_subscription(
            InertiaStamped, PAYLOAD_ESTIMATE_TOPIC, self.payload_estimate, LATCHED_QOS
        )
        self._parameters = {
            node: AsyncParameterClient(n, node) for node in ("leg_driver", "planner", "state")
        }
        self._triggers = {
            service: n.create_client(Trigger, service) for service in STATE_TRIGGERS.values()
        }
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, STATE_QOS)
        self._trajectory_pub = n.create_publisher(
            JointTrajectory, "/leg_driver/trajectory", STATE_QOS
        )
        self._plan_pose = n.create_client(GetPlan, "/planner/plan_pose")
        self._plan_trajectory = n.create_client(GetPlan, "/planner/plan_trajectory")
        self._execute = n.create_client(Trigger, "/leg_driver/execute")
        self._stop = n.create_client(Trigger, "/leg_driver/stop")
        self._enable = n.create_client(SetBool, "/leg_driver/enable")
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(n)
        self._spinner = BackgroundSpinner(executor, "assembler_client").start()

    def close(self) -> None:
        self._spinner.stop()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "StackClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- diagnostics: the reasons --

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            with self._diag_lock:
                latest = self._diagnostics.setdefault(status.name, _Latest())
            latest(status)

    def diagnostic(self, name: str) -> _Latest:
        with self._diag_lock:
            return self._diagnostics.setdefault(name, _Latest())

    # -- readiness --

    def wait_ready(self, timeout: float = READY_TIMEOUT, need_state: bool = True) -> None:
        """Every service answers and (``need_state``) a measured pose arrives."""
        deadline = time.monotonic() + timeout
        for c in (self._plan_pose, self._plan_trajectory, self._execute, self._stop, self._enable):
            if not c.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                raise StackError(f"service {c.srv_name} not available within {timeout:g} s")
        if need_state:
            self.plates.wait(
                -math.inf,
                max(0.0, deadline - time.monotonic()),
                "/state/plates (is the state node up?)",
            )

    # -- planner --

    def plan_pose(self, goal: np.ndarray, timeout: float = SERVICE_TIMEOUT) -> Plan:
        """OPT for the (6,) TAA end-effector goal (m, rad, base_link)."""
        return self.request("plan_pose", GetPlan.Request(goal=pose_stamped(goal)), timeout)

    def plan_trajectory(
        self, goal: np.ndarray, start: np.ndarray | None = None, timeout: float = SERVICE_TIMEOUT
    ) -> tuple[Plan, JointTrajectory]:
        """A trajectory from ``start`` ((6,) TAA; None = the measured pose) to ``goal``, and the
        24-leg JointTrajectory the planner latched for it."""
        sent = time.monotonic()
        plan = self.request(
            "plan_trajectory",
            GetPlan.Request(goal=pose_stamped(goal), start=pose_stamped(start)),
            timeout,
        )
        return plan, self.planned_trajectory.wait(sent, REASON_WAIT, PLANNED_TRAJECTORY_TOPIC)

    def request(
        self, service: str, request: GetPlan.Request, timeout: float = SERVICE_TIMEOUT
    ) -> Plan:
        """Send a GetPlan request as it is to ``/planner/<service>``; StackError with the
        planner's reason if the answer is an empty path."""
        client = {"plan_pose": self._plan_pose, "plan_trajectory": self._plan_trajectory}[service]
        sent = time.monotonic()
        response = self._call(client, request, timeout)
        round_trip = time.monotonic() - sent
        report = self.diagnostic(f"planner: {service}")
        try:
            status = report.wait(sent, REASON_WAIT, f"planner report of {service}")
            message, values = status.message, {kv.key: kv.value for kv in status.values}
        except StackError:
            message, values = "(no report on /diagnostics)", {}
        if not response.plan.poses:
            raise StackError(f"{service} failed: {message}")
        T = np.array(
            [pose_stamped_to_transform(p, f"{service} response") for p in response.plan.poses]
        )
        return Plan(T, message, values, round_trip)

    # -- leg driver --

    def enable(self, on: bool = True, timeout: float = TRIGGER_TIMEOUT) -> str:
        return self._trigger(
            self._enable, SetBool.Request(data=on), "enable" if on else "disable", timeout
        )

    def execute(self, timeout: float = TRIGGER_TIMEOUT) -> str:
        return self._trigger(self._execute, Trigger.Request(), "execute", timeout)

    def stop(self, timeout: float = TRIGGER_TIMEOUT) -> str:
        return self._trigger(self._stop, Trigger.Request(), "stop", timeout)

    def send_trajectory(self, trajectory: JointTrajectory, timeout: float = ACCEPT_TIMEOUT) -> str:
        """Publish to the leg driver and wait until it accepts (a new goal) or rejects it."""
        before = self.driver_status.msg
        known = {_goal_id(s) for s in before.status_list} if before else set()
        sent = time.monotonic()
        self._trajectory_pub.publish(trajectory)
        report = self.diagnostic("leg_driver: trajectory")
        deadline = sent + timeout
        while time.monotonic() < deadline:
            status = self.driver_status.msg
            new = [s for s in (status.status_list if status else []) if _goal_id(s) not in known]
            if new:
                return f"accepted as goal {_goal_id(new[-1])}"
            if report.stamp > sent and "rejected" in report.msg.message:
                raise StackError(f"leg driver: {report.msg.message}")
            time.sleep(ACCEPT_POLL)
        raise StackError(
            f"leg driver neither accepted nor rejected the trajectory within {timeout:g} s "
            "(is /leg_driver/trajectory subscribed?)"
        )

    def move(self, goal: np.ndarray) -> tuple[Plan, str]:
        """Plan from the measured pose to ``goal`` ((6,) TAA), send, execute and wait for the
        goal's end: the plan and SUCCEEDED / CANCELED / ABORTED / TIMED OUT."""
        plan, trajectory = self.plan_trajectory(goal)
        goal_id = self.send_trajectory(trajectory).rsplit(" ", 1)[1]  # "accepted as goal <id>"
        self.execute()
        end = trajectory.points[-1].time_from_start
        deadline = time.monotonic() + MOVE_OVERRUN * (end.sec + 1e-9 * end.nanosec) + MOVE_MARGIN
        while time.monotonic() < deadline:
            status = self.driver_status.msg
            ours = [s.status for s in status.status_list if _goal_id(s) == goal_id]
            if ours and ours[-1] in GOAL_ENDS:
                return plan, GOAL_ENDS[ours[-1]]
            time.sleep(ACCEPT_POLL)
        return plan, "TIMED OUT"

    def _move_retrying(self, goal: np.ndarray, what: str) -> None:
        """:meth:`move`, and after a safety stop (the driver holds, latched) what an operator
        does: enable and move again from where the legs stand, MOVE_ATTEMPTS in all."""
        stops = []
        for _ in range(MOVE_ATTEMPTS):
            _, outcome = self.move(goal)
            if outcome == "SUCCEEDED":
                return
            why = self.diagnostic("leg_driver: safety").msg
            stops.append(f"{outcome} ({why.message if why else 'no report'})")
            self.enable(True)
        raise StackError(f"{what}: {MOVE_ATTEMPTS} motions stopped: {'; '.join(stops)}")

    def identify_payload(
        self, hold: float = IDENTIFY_HOLD, tilt: float | None = None
    ) -> tuple[str, InertiaStamped]:
        """The identification motion inside a session of the state node: hold still where the
        robot stands, then at each tilt of ``core.payload_id.identification_goals`` (planned
        and executed; the legs must be enabled); the state node's answer and its latched
        estimate. StackError if a motion does not succeed or the state node refuses."""
        from assembler_ros.core.payload_id import identification_goals

        ee = self.end_effector.wait(-math.inf, REASON_WAIT, "/state/end_effector")
        T = pose_stamped_to_transform(ee, "/state/end_effector")
        goals = identification_goals(T) if tilt is None else identification_goals(T, tilt)
        self.state_trigger(STATE_TRIGGERS["identify-start"])
        for k, goal in enumerate(goals):
            if k:  # the first is where the robot stands
                self._move_retrying(goal, f"identification pose {k + 1}")
            time.sleep(hold)
        sent = time.monotonic()
        message = self.state_trigger(STATE_TRIGGERS["identify-finish"])
        return message, self.payload_estimate.wait(sent, REASON_WAIT, PAYLOAD_ESTIMATE_TOPIC)

    def lock_legs(
        self, lengths: dict[str, float], timeout: float = ACCEPT_TIMEOUT
    ) -> dict[str, float]:
        """Ask the leg driver to hold exactly these legs locked (NaN: where each stands; {}:
        unlock all) and wait for its answer: the set in force, joint name -> held length (m)."""
        sent = time.monotonic()
        self._lock_pub.publish(
            JointState(name=list(lengths), position=[float(v) for v in lengths.values()])
        )
        report = self.diagnostic("leg_driver: locked legs")
        deadline = sent + timeout
        while time.monotonic() < deadline:
            msg = self.locked_legs.msg
            if self.locked_legs.stamp > sent and sorted(msg.name) == sorted(lengths):
                return dict(zip(msg.name, msg.position))
            if report.stamp > sent and "refused" in report.msg.message:
                raise StackError(f"leg driver: {report.msg.message}")
            time.sleep(ACCEPT_POLL)
        raise StackError(f"leg driver did not answer the lock request within {timeout:g} s")

    def set_parameter(
        self, node: str, name: str, value: Any, timeout: float = TRIGGER_TIMEOUT
    ) -> None:
        """Set one parameter of ``node`` (leg_driver, planner or state); StackError with the
        node's reason if refused."""
        client = self._parameters[node]
        if not client.wait_for_services(timeout_sec=timeout):
            raise StackError(f"{node} parameter services not available")
        future = client.set_parameters([Parameter(name, value=value)])
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise StackError(f"{node}: no answer to setting {name} within {timeout:g} s")
        result = future.result().results[0]
        if not result.successful:
            raise StackError(f"{node}: {name}: {result.reason}")

    def state_trigger(self, service: str, timeout: float = TRIGGER_TIMEOUT) -> str:
        """Call one of the state node's Trigger services (a STATE_TRIGGERS value); its answer,
        StackError with its message if it refused."""
        return self._trigger(self._triggers[service], Trigger.Request(), service, timeout)

    def record_joint_states(self, path: str) -> JointStateLog:
        """Write every /joint_states message from now on to ``path`` (JSON Lines) until the
        returned log is closed."""
        log = JointStateLog(path)
        self.node.create_subscription(JointState, "/joint_states", log, STATE_QOS)
        return log

    def _trigger(self, client, request, what: str, timeout: float) -> str:
        response = self._call(client, request, timeout)
        if not response.success:
            raise StackError(f"{what}: {response.message}")
        return response.message

    def _call(self, client, request, timeout: float):
        if not client.wait_for_service(timeout_sec=min(timeout, READY_TIMEOUT)):
            raise StackError(f"service {client.srv_name} not available")
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise StackError(f"{client.srv_name}: no answer within {timeout:g} s")
        return future.result()


def _goal_id(status) -> str:
    return str(uuid.UUID(bytes=bytes(status.goal_info.goal_id.uuid)))


def pose_stamped(taa: np.ndarray | None) -> PoseStamped:
    """PoseStamped in base_link of a (6,) TAA pose; an empty frame_id for None (= measured)."""
    if taa is None:
        return PoseStamped()
    return conversions.pose_stamped(taa_to_transform(taa), Time())


# -- command line --


def _goal(values: list[float]) -> np.ndarray:
    goal = finite_array(values)
    if goal is None:
        raise StackError(f"--goal: need 6 finite numbers (x y z m, rx ry rz rad), got {values}")
    return goal


ECHO = {
    "joint_states": "joint_states",
    "state/plates": "plates",
    "state/end_effector": "end_effector",
    "planner/plates": "planned_plates",
    "planner/joint_trajectory": "planned_trajectory",
    "leg_driver/status": "driver_status",
    "leg_driver/locked_legs": "locked_legs",
    "state/payload_estimate": "payload_estimate",
}
LATCHED = (
    "planner/plates",
    "planner/joint_trajectory",
    "leg_driver/status",
    "leg_driver/locked_legs",
    "state/payload_estimate",
)


def _lock_lengths(items: list[str]) -> dict[str, float]:
    """NAME[=LENGTH] arguments: name -> length (m), NaN where none is given."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name] = float(value) if sep else math.nan
        except ValueError:
            raise StackError(f"lock {item}: the length must be a number (m)") from None
    return out


def _print_plan(plan: Plan) -> None:
    print(f"{plan.message} (round trip {1e3 * plan.round_trip:.0f} ms)")
    for key, value in plan.values.items():
        print(f"  {key}: {value}")
    end_effector = np.round(transform_to_taa(plan.T_base_ee[-1]), 5).tolist()
    print(f"  end effector (x y z m, rx ry rz rad): {end_effector}")


def run(args: argparse.Namespace, client: StackClient) -> None:
    client.wait_ready(
        args.timeout, need_state=args.command == "plan-trajectory" and args.start is None
    )
    if args.command == "plan-pose":
        _print_plan(client.plan_pose(_goal(args.goal)))
    elif args.command == "plan-trajectory":
        plan, trajectory = client.plan_trajectory(
            _goal(args.goal), None if args.start is None else _goal(args.start)
        )
        _print_plan(plan)
        print(
            f"  {len(trajectory.points)} waypoints on /planner/joint_trajectory "
            "(send with: assembler_client send)"
        )
    elif args.command == "send":
        trajectory = client.planned_trajectory.wait(
            -math.inf, args.timeout, PLANNED_TRAJECTORY_TOPIC
        )
        print(client.send_trajectory(trajectory))
    elif args.command in ("execute", "stop"):
        print(getattr(client, args.command)())
    elif args.command in ("enable", "disable"):
        print(client.enable(args.command == "enable"))
    elif args.command in ("lock", "unlock"):
        held = client.lock_legs(_lock_lengths(args.legs) if args.command == "lock" else {})
        print(", ".join(f"{k} held at {v:.6f} m" for k, v in held.items()) or "no leg locked")
    elif args.command in STATE_TRIGGERS:
        print(client.state_trigger(STATE_TRIGGERS[args.command]))
    elif args.command == "record-joint-states":
        log = client.record_joint_states(args.out)
        try:
            time.sleep(args.duration)
        finally:
            log.close()
        print(f"{log.count} joint states written to {args.out}")
    else:
        latest = getattr(client, ECHO[args.topic])
        after = -math.inf if args.topic in LATCHED else time.monotonic()
        for _ in range(args.count):
            msg = latest.wait(after, args.timeout, f"/{args.topic}")
            after = latest.stamp
            print(msg)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="assembler_client",
        description="Call the Assembler stack's services and "
        "read its topics (run inside the stack's network namespace).",
    )
    p.add_argument(
        "--timeout", type=float, default=READY_TIMEOUT, help="s to wait for the nodes (default 30)"
    )
    p.set_defaults(start=None)
    sub = p.add_subparsers(dest="command", required=True)
    for name, text in (
        ("plan-pose", "force-optimal pose for a goal (/planner/plan_pose)"),
        ("plan-trajectory", "trajectory to a goal (/planner/plan_trajectory)"),
    ):
        s = sub.add_parser(name, help=text)
        s.add_argument(
            "--goal", type=float, nargs=6, required=True, metavar=("X", "Y", "Z", "RX", "RY", "RZ")
        )
        if name == "plan-trajectory":
            s.add_argument(
                "--start",
                type=float,
                nargs=6,
                metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                help="end-effector start (default: the measured pose)",
            )
    sub.add_parser("send", help="send the planner's latched trajectory to the leg driver")
    for name in ("execute", "stop", "enable", "disable"):
        sub.add_parser(name, help=f"/leg_driver/{'enable' if name == 'disable' else name}")
    lk = sub.add_parser(
        "lock", help="hold legs locked (/leg_driver/lock_request: the whole set in force)"
    )
    lk.add_argument(
        "legs", nargs="+", metavar="NAME[=LENGTH]", help="sp<i>_leg<j>; no length: where it stands"
    )
    sub.add_parser("unlock", help="unlock every leg (an empty /leg_driver/lock_request)")
    sub.add_parser(
        "calibrate",
        help="estimate the load-cell offsets at the held pose (/state/calibrate_load_cells)",
    )
    sub.add_parser(
        "identify-start",
        help="start a payload identification: hold still at 2-3 poses (see assembler identify)",
    )
    sub.add_parser(
        "identify-finish",
        help="estimate the payload from the holds since identify-start (/state/payload_estimate)",
    )
    rec = sub.add_parser(
        "record-joint-states", help="write /joint_states as JSON Lines (for assembler identify)"
    )
    rec.add_argument("--out", required=True, help="file to write")
    rec.add_argument("--duration", type=float, required=True, help="s to record")
    e = sub.add_parser("echo", help="print messages of a topic")
    e.add_argument("topic", choices=sorted(ECHO))
    e.add_argument("--count", type=int, default=1)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    client = None
    try:
        client = StackClient()
        run(args, client)
        return 0
    except StackError as e:
        print(f"assembler_client: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        if client is not None:
            client.close()


if __name__ == "__main__":
    sys.exit(main())
