"""``leg_driver``: the ROS 2 node around ``driver.control.LegDriver`` (msg_docs/leg_driver.md).

Thin on purpose: messages <-> numpy (``nodes.conversions``), parameters <-> ``DriverConfig``,
and a publishing timer that reads the driver's latest snapshot, decoupled from the control
loop (which runs on its own thread). Interfaces (relative names, node ``leg_driver``):

- sub ``~/trajectory`` trajectory_msgs/JointTrajectory: validated and loaded (or rejected
  with the reason on /diagnostics and in the log);
- srv ``~/execute``, ``~/stop`` (std_srvs/Trigger), ``~/enable`` (std_srvs/SetBool);
- sub ``~/stop_request`` std_msgs/String: another node (the state node's contact detector)
  asks for the ``stop``, ``data`` the reason, which the status and the log then carry;
- sub ``~/lock_request`` sensor_msgs/JointState: the operator's set of locked legs (names,
  held lengths m, NaN: where it stands; an empty message unlocks all), answered on
  ``~/locked_legs`` (latched JointState, the set in force), /diagnostics and the log;
- pub ``joint_states`` sensor_msgs/JointState (measured length m, velocity m/s, load-cell
  effort N; stamped at CAN receive time), ``~/setpoints`` sensor_msgs/JointState (the
  commanded setpoints), ``~/status`` action_msgs/GoalStatusArray, ``/diagnostics``.

``python -m assembler_ros.nodes.leg_driver --ros-args --params-file config/leg_driver.yaml``.
On SIGINT/SIGTERM the safe stop (brake to rest, disable the actuators) runs in ``finally``.
"""

from __future__ import annotations

import os
import queue
import sys
import threading
from typing import Any

import can
import numpy as np
from action_msgs.msg import GoalStatusArray
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from assembler_ros.can.legs import LEG_NAMES, NUM_LEGS, NUM_SPS
from assembler_ros.can.protocol import ProtocolError
from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import AssemblerConfig, ConfigError, load_config
from assembler_ros.core.parameters import Param, Rule, Table, integer, number
from assembler_ros.driver.config import PARAMETERS as DRIVER_PARAMETERS
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import STOP_REQUEST_REFUSED, LegDriver
from assembler_ros.driver.locks import Locks
from assembler_ros.driver.safety import Level
from assembler_ros.driver.trajectory import TrajectoryError
from assembler_ros.nodes.common import (
    LATCHED_QOS,
    STATE_QOS,
    TIMER_PERIOD_MAX,
    TIMER_PERIOD_MIN,
    Throttle,
    log_at_level,
    run_node,
)
from assembler_ros.nodes.conversions import (
    driver_diagnostics,
    driver_trajectory,
    goal_status_array,
    leg_joint_state,
    lock_request_args,
    locked_legs_joint_state,
    locks_diagnostic,
)
from assembler_ros.nodes.parameters import ASSEMBLER_CONFIG, ParameterNode
from assembler_ros.nodes.sim import FAULT_NAME, carried_payload
from assembler_ros.sim.process import IPC_INTERFACE, SimProcess, SimProcessError
from assembler_ros.sim.simulator import SimConfig, fault_named

#: The node's own parameters (the driver's are DriverConfig's fields).
_JOINT_NAMES = Rule(
    "comma-separated joint names sp<i>_leg<j>",
    lambda v: all(n in LEG_NAMES for n in _names(v)),
    form="{name}: {text}, got {value!r}",
)
_THREE_FINITE = Rule("expected 3 finite numbers", lambda v: finite_array(v, (3,)) is not None)
NODE_PARAMETERS = Table(
    ASSEMBLER_CONFIG,
    # A faster timer would only republish the same snapshot, taking the GIL from the control loop.
    Param(
        "publish_rate_hz",
        "double",
        50.0,
        "Hz",
        "joint_states and setpoints publishing; 1 .. rate_hz",
    ),
    Param(
        "diagnostics_period",
        "double",
        1.0,
        "s",
        "between periodic status and /diagnostics (plus one on every change)",
        number(
            f"must lie in [{TIMER_PERIOD_MIN:g}, {TIMER_PERIOD_MAX:g}] s",
            low=TIMER_PERIOD_MIN,
            high=TIMER_PERIOD_MAX,
        ),
    ),
    Param(
        "simulate",
        "bool",
        False,
        "-",
        "run the simulator in a process of its own, on the ipc bus of the "
        "channel (interface virtual only)",
        read_only=True,
    ),
    # fault injection into the simulator this node runs, as the assembler_sim node's
    Param(
        "simulate_stuck_legs",
        "string",
        "",
        "-",
        "with simulate: actuators the simulator holds stuck, comma-separated joint names "
        "(sp<i>_leg<j>); applied when set",
        _JOINT_NAMES,
    ),
    Param(
        "simulate_stuck_fault",
        "string",
        "overcurrent",
        "-",
        "with simulate: the fault the simulate_stuck_legs report while stuck ('': none)",
        FAULT_NAME,
    ),
    Param(
        "simulate_spiked_legs",
        "string",
        "",
        "-",
        "with simulate: load cells that read simulate_spike_force extra (an offset step), "
        "comma-separated joint names; applied when set",
        _JOINT_NAMES,
    ),
    Param(
        "simulate_spike_force",
        "double",
        0.0,
        "N",
        "with simulate: added to the simulate_spiked_legs' readings",
        number("must be a finite number (N)"),
    ),
    Param(
        "simulate_external_force",
        "double[3]",
        [0.0, 0.0, 0.0],
        "N",
        "with simulate: a force from outside the robot, base frame, on plate "
        "simulate_external_force_plate at simulate_external_force_point (zero: none); "
        "applied when set",
        _THREE_FINITE,
    ),
    Param(
        "simulate_external_force_plate",
        "int",
        NUM_SPS,
        "-",
        f"with simulate: the plate the external force acts on, 1..{NUM_SPS} "
        f"({NUM_SPS}: the end effector)",
        integer(f"must be a plate 1..{NUM_SPS}", low=1, high=NUM_SPS),
    ),
    Param(
        "simulate_external_force_point",
        "double[3]",
        [0.0, 0.0, 0.0],
        "m",
        "with simulate: where the external force acts, in that plate's frame",
        _THREE_FINITE,
    ),
)
#: With simulate: the payload the simulated robot carries (the description's by default, so
#: declared once the description is loaded).
SIM_PAYLOAD = carried_payload("simulate_")
PARAMETERS = DRIVER_PARAMETERS + NODE_PARAMETERS + SIM_PAYLOAD
STUCK = {"simulate_stuck_legs", "simulate_stuck_fault"}
SPIKE = {"simulate_spiked_legs", "simulate_spike_force"}
PUSH = {
    "simulate_external_force",
    "simulate_external_force_plate",
    "simulate_external_force_point",
}
SIM_INJECTION = STUCK | SPIKE | PUSH
# executor and validation thread at SCHED_FIFO thread_priority - 20: below the control
# loop (50) and the simulator (40); an equal FIFO priority would never yield them the CPU
EXECUTOR_PRIORITY_DROP = 20
MESSAGE_ENVELOPE = 65536  # bytes allowed for a trajectory message's header and joint names
# trajectories waiting for validation; more are rejected, not queued without bound
VALIDATION_QUEUE = 2
VALIDATION_JOIN = 5.0  # s for the validation thread to finish at shutdown


def _names(text: Any) -> list[str]:
    """The joint names of a comma-separated parameter ('' for none)."""
    return [n.strip() for n in str(text).split(",") if n.strip()]


def trajectory_bytes_max(points_max: int) -> int:
    """The largest serialized JointTrajectory (CDR) that can hold ``points_max`` points of
    NUM_LEGS joints: each point 4 arrays of NUM_LEGS doubles, length and padding, and a
    Duration; MESSAGE_ENVELOPE for the header and joint names."""
    return MESSAGE_ENVELOPE + points_max * (4 * (8 + 8 * NUM_LEGS) + 8)


def _check_publish_rate(publish_rate_hz: Any, rate_hz: Any) -> None:
    """ConfigError unless the publishing timer runs at 1 Hz .. the control rate (there is
    no newer snapshot to publish faster, and each tick takes the GIL from the control loop)."""
    if not isinstance(rate_hz, (int, float)) or isinstance(rate_hz, bool):
        return  # DriverConfig names it
    if (
        isinstance(publish_rate_hz, bool)
        or not isinstance(publish_rate_hz, (int, float))
        or not 1.0 <= publish_rate_hz <= rate_hz
    ):
        raise ConfigError(
            f"publish_rate_hz: must lie in [1, rate_hz = {rate_hz:g}] Hz, got {publish_rate_hz!r}"
        )


class LegDriverNode(ParameterNode):
    """The leg driver node. ``bus`` replaces the bus the parameters describe (tests inject a
    ``sim.faulty_bus.FaultyBus``); other keyword arguments go to rclpy's Node."""

    def __init__(self, bus: can.BusABC | None = None, **node_kwargs):
        super().__init__("leg_driver", **node_kwargs)
        self.driver: LegDriver | None = None
        self.sim: SimProcess | None = None
        self._assembler: AssemblerConfig | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        values = self.declare_table(DRIVER_PARAMETERS + NODE_PARAMETERS)
        self._assembler = load_config(values["assembler_config"] or None)
        values |= self.declare_table(SIM_PAYLOAD, self._assembler)
        config = driver_config({n: values[n] for n in DRIVER_PARAMETERS.names}, self._assembler)
        # simulate: this driver and the simulator's own process share the channel's ipc bus
        bus = bus or can.Bus(
            interface=IPC_INTERFACE if values["simulate"] else config.interface,
            channel=config.channel,
        )
        try:
            if values[
                "simulate"
            ]:  # after the bus, so the driver hears the simulator's first status
                self.sim = SimProcess(
                    config.channel,
                    self._assembler,
                    SimConfig(
                        payload_mass=values["simulate_payload_mass"],
                        payload_point=np.array(values["simulate_payload_point"]),
                    ),
                )
            self.driver = LegDriver(config, bus, owns_bus=True).start()
        except Exception:
            if self.sim is not None:
                self.sim.close()
            bus.shutdown()
            raise
        self._validation_queue: queue.Queue[bytes | None] = queue.Queue(maxsize=VALIDATION_QUEUE)
        self._validator = threading.Thread(
            target=self._validate_forever, name="trajectory-validation", daemon=True
        )
        self._validator.start()
        self._last_feedback = 0.0
        self._last_setpoint = 0.0
        self._diagnostics = Throttle()  # at once on a new snapshot revision
        self._event_seq = 0
        self._joint_pub = self.create_publisher(JointState, "joint_states", STATE_QOS)
        self._setpoint_pub = self.create_publisher(JointState, "~/setpoints", STATE_QOS)
        self._status_pub = self.create_publisher(GoalStatusArray, "~/status", LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        # latched: a late subscriber (the operator's tool, a restarted planner) sees the set
        self._locks_pub = self.create_publisher(JointState, "~/locked_legs", LATCHED_QOS)
        self._published_locks: Locks | None = None
        # volatile: a restarted driver must not lock legs from a request made to its
        # predecessor (nothing is locked automatically)
        self.create_subscription(JointState, "~/lock_request", self._on_lock_request, STATE_QOS)
        # reliable: a lost request is a motion that goes on; volatile: a restarted driver must
        # not stop on a request made to its predecessor (it starts disabled anyway)
        self.create_subscription(String, "~/stop_request", self._on_stop_request, STATE_QOS)
        # raw: rclpy's conversion of a message to Python holds the GIL throughout (a 1e5-point
        # one stalled the control loop 30+ ms), so the size is checked on the serialized bytes
        # and only a message that can be a valid trajectory is converted, off the executor
        self.create_subscription(
            JointTrajectory, "~/trajectory", self._on_trajectory, STATE_QOS, raw=True
        )
        self.create_service(Trigger, "~/execute", self._on_execute)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_service(SetBool, "~/enable", self._on_enable)
        self._timer = self.create_timer(1.0 / values["publish_rate_hz"], self._publish)
        self.get_logger().info(
            f"leg driver on {config.interface}:{config.channel} at {config.rate_hz:g} Hz; "
            f"{config.bus_load.describe()}"
            + (
                f"; simulator process {self.sim.pid} on {IPC_INTERFACE}:{config.channel}"
                if self.sim
                else ""
            )
        )

    # -- parameters --

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        try:
            if self.driver is not None:
                fixed = PARAMETERS.restart_only(changes)
                if fixed:
                    raise ConfigError(f"{fixed[0]}: cannot change while running, restart the node")
            merged = self.merged_parameters(changes)
            NODE_PARAMETERS.check(merged)
            _check_publish_rate(merged["publish_rate_hz"], merged["rate_hz"])
            if merged["simulate"] and merged["interface"] != "virtual":
                raise ConfigError(
                    f"simulate: the simulated bus needs interface 'virtual', "
                    f"got {merged['interface']!r}"
                )
            for name in ("simulate_stuck_legs", "simulate_spiked_legs"):
                if merged[name] and not merged["simulate"]:
                    raise ConfigError(f"{name}: needs simulate:=true (no simulator here)")
            assembler = self._assembler or load_config(merged["assembler_config"] or None)
            SIM_PAYLOAD.check(merged)
            config = driver_config({n: merged[n] for n in DRIVER_PARAMETERS.names}, assembler)
        except ConfigError as e:
            return SetParametersResult(successful=False, reason=str(e))
        # fault injection reaches the simulator only: it is no driver change, and applies
        # mid-motion, which is when a leg fails
        if self.driver is not None and set(changes) - SIM_INJECTION:
            result = self.driver.reconfigure(config)
            if not result.ok:
                return SetParametersResult(successful=False, reason=result.message)
            if "publish_rate_hz" in changes:
                self._timer.timer_period_ns = int(1e9 / changes["publish_rate_hz"])
        if self.sim is not None:
            self._inject(merged, set(changes))
        return SetParametersResult(successful=True)

    def _inject(self, merged: dict[str, Any], changed: set[str]) -> None:
        """Apply the simulator fault injections among ``changed`` (checked values)."""
        assert self.sim is not None
        log = self.get_logger()
        if STUCK & changed:
            stuck = sorted({LEG_NAMES.index(n) for n in _names(merged["simulate_stuck_legs"])})
            self.sim.stick([k for k in range(NUM_LEGS) if k not in stuck], False)
            self.sim.stick(stuck, True, fault_named(merged["simulate_stuck_fault"]))
            log.warning(f"simulator: actuators {stuck} stuck (fault injection)")
        if SPIKE & changed:
            spiked = sorted({LEG_NAMES.index(n) for n in _names(merged["simulate_spiked_legs"])})
            force = float(merged["simulate_spike_force"])
            self.sim.spike_load_cell(list(range(NUM_LEGS)), 0.0)
            self.sim.spike_load_cell(spiked, force)
            log.warning(
                f"simulator: load cells {spiked} read {force:+g} N extra (fault injection)"
            )
        if PUSH & changed:
            plate, force = (
                merged["simulate_external_force_plate"],
                merged["simulate_external_force"],
            )
            for k in range(1, NUM_SPS + 1):  # one push at a time: the others removed
                if k != plate:
                    self.sim.apply_external_force(k, (0.0, 0.0, 0.0))
            self.sim.apply_external_force(plate, force, merged["simulate_external_force_point"])
            log.warning(
                f"simulator: external force {list(force)} N on plate {plate} at "
                f"{list(merged['simulate_external_force_point'])} m (fault injection)"
            )

    # -- requests --

    def _on_trajectory(self, raw: bytes) -> None:
        """Hand the serialized message to the validation thread: the executor stays free for
        execute and stop. A message too large for trajectory_points_max points is rejected
        unread; at most VALIDATION_QUEUE wait, a further one is rejected at once."""
        assert self.driver is not None  # set in __init__, before any callback exists
        limit = trajectory_bytes_max(self.driver.config.trajectory_points_max)
        if len(raw) > limit:
            self.driver.reject(
                f"trajectory rejected: a {len(raw)}-byte message, more than {limit} bytes "
                f"(trajectory_points_max {self.driver.config.trajectory_points_max} points of "
                f"{NUM_LEGS} joints): not read"
            )
            return
        try:
            self._validation_queue.put_nowait(raw)
        except queue.Full:
            self.driver.reject(
                f"trajectory rejected: {VALIDATION_QUEUE} trajectories wait for validation; "
                f"send it again when they are answered"
            )

    def _validate_forever(self) -> None:
        # the executor's priority: validating holds the GIL in bursts, and a preempted
        # normal-priority holder would stall the control loop behind any busy process
        assert self.driver is not None  # set in __init__, before any callback exists
        _at_executor_priority(self.driver.config.thread_priority)
        while (raw := self._validation_queue.get()) is not None:
            self._validate(raw)

    def _validate(self, raw: bytes) -> None:
        assert self.driver is not None  # set in __init__, before any callback exists
        try:
            msg = deserialize_message(raw, JointTrajectory)
            result = self.driver.submit(*driver_trajectory(msg, self.driver.config))
        except TrajectoryError as e:
            result = self.driver.reject(f"trajectory rejected: {e}")
        except Exception as e:  # noqa: BLE001 - one message must never take the driver down
            result = self.driver.reject(
                f"trajectory rejected: internal error while validating: {e!r}"
            )
        if result.ok:  # a rejection is a driver event (WARN), logged with the others: not twice
            self._log(Level.OK, result.message)

    def _log(self, level: Level, text: str) -> None:
        # the one path of driver events and accepted trajectories to the log (tests record it)
        log_at_level(self.get_logger(), level, text)

    def _on_execute(self, request, response):
        result = self.driver.execute()
        response.success, response.message = result.ok, result.message
        return response

    def _on_lock_request(self, msg: JointState) -> None:
        """Hand a lock request to the driver: the answer is a driver event (logged), and shows
        on ``~/locked_legs`` and /diagnostics. One bad message never takes the node down."""
        assert self.driver is not None  # set in __init__, before any callback exists
        try:
            self.driver.lock(*lock_request_args(msg))
        except Exception as e:  # noqa: BLE001 - the driver answers with a Result, never raises
            self._log(Level.ERROR, f"lock request refused: internal error: {e!r}")

    def _on_stop_request(self, msg: String) -> None:
        """Hand another node's stop request to the driver, as the stop service does: its
        answer is a driver event (logged). One the loop did not serve is logged here."""
        assert self.driver is not None  # set in __init__, before any callback exists
        try:
            result = self.driver.stop_request(msg.data)
        except Exception as e:  # noqa: BLE001 - the driver answers with a Result, never raises
            self._log(Level.ERROR, f"stop request failed: internal error: {e!r}")
            return
        if not result.ok and not result.message.startswith(STOP_REQUEST_REFUSED):
            self._log(Level.ERROR, f"stop request not served: {result.message}")

    def _on_stop(self, request, response):
        result = self.driver.stop()
        response.success, response.message = result.ok, result.message
        return response

    def _on_enable(self, request, response):
        result = self.driver.enable(request.data)
        response.success, response.message = result.ok, result.message
        return response

    # -- publishing (decoupled from the control loop) --

    def _publish(self) -> None:
        assert self.driver is not None  # set in __init__, before any callback exists
        snap = self.driver.snapshot()
        complete = np.all(np.isfinite(snap.positions)) and np.all(np.isfinite(snap.forces))
        if (
            snap.feedback_stamp > self._last_feedback and complete
        ):  # never a stale or partial state
            self._last_feedback = snap.feedback_stamp
            self._joint_pub.publish(
                leg_joint_state(snap.feedback_stamp, snap.positions, snap.velocities, snap.forces)
            )
        if snap.setpoints is not None and snap.setpoint_stamp > self._last_setpoint:
            self._last_setpoint = snap.setpoint_stamp
            assert snap.setpoint_velocities is not None  # sent with the setpoints
            self._setpoint_pub.publish(
                leg_joint_state(
                    snap.setpoint_stamp, snap.setpoints, snap.setpoint_velocities, None
                )
            )
        if snap.locks is not self._published_locks:
            self._published_locks = snap.locks
            self._locks_pub.publish(locked_legs_joint_state(snap.locks))
        for seq, level, text in self.driver.events_since(self._event_seq):
            self._log(level, text)
            self._event_seq = seq
        if self._diagnostics.due(self.get_parameter("diagnostics_period").value, snap.revision):
            self._status_pub.publish(goal_status_array(snap.goals))
            config = self.driver.config
            hardware = f"{config.interface}:{config.channel}"
            diagnostics = driver_diagnostics(
                snap,
                hardware,
                self.driver.timing(),
                self.driver.bus_load,
                self.get_clock().now().to_msg(),
            )
            diagnostics.status.append(locks_diagnostic(snap, hardware))
            self._diag_pub.publish(diagnostics)

    # -- shutdown --

    def shutdown(self) -> str:
        """The safe stop, then close the driver (and the simulator process)."""
        summary = self.driver.safe_stop() if self.driver is not None else "safe stop: no driver"
        self._validation_queue.put(None)  # after the trajectories already waiting
        self._validator.join(VALIDATION_JOIN)
        if self.driver is not None:
            self.driver.close()
        if self.sim is not None:
            try:
                self.sim.close()
            except SimProcessError as e:  # the summary still reaches the log
                summary += f"; {e}"
        return summary


def _make_node() -> LegDriverNode:
    """The node, and this (its executor's) thread at SCHED_FIFO EXECUTOR_PRIORITY_DROP below the
    control loop: a normal-priority thread preempted while holding the GIL would stall the
    control loop (and the in-process simulator) behind every busy process on the machine."""
    node = LegDriverNode()
    assert node.driver is not None  # a node without a driver raises in __init__
    refused = _at_executor_priority(node.driver.config.thread_priority)
    if refused:
        node.get_logger().warning(
            f"executor thread at normal scheduling ({refused}): expect control-loop jitter "
            "when the machine is busy"
        )
    return node


def _at_executor_priority(priority: int) -> str | None:
    """Put the calling thread at SCHED_FIFO ``priority`` - EXECUTOR_PRIORITY_DROP (nothing for
    0); the reason if refused."""
    if priority > 0:
        try:
            os.sched_setscheduler(
                0, os.SCHED_FIFO, os.sched_param(max(1, priority - EXECUTOR_PRIORITY_DROP))
            )
        except (OSError, AttributeError) as e:
            return str(e)
    return None


def main(args: list[str] | None = None) -> int:
    # one thread: rclpy's multi-threaded executor contends for the GIL with the control
    # loop (tens of ms under load); the driver answers every request within a cycle or
    # two, enable within command_timeout
    return run_node(
        _make_node,
        "leg_driver",
        args,
        threads=1,
        errors=(ProtocolError, can.CanError, ValueError, OSError),
    )


if __name__ == "__main__":
    sys.exit(main())
