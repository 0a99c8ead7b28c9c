"""``planner``: the ROS 2 node around OPT and the trajectory planners (msg_docs/planner.md).

Thin on purpose: messages <-> numpy, parameters <-> :class:`PlannerSettings`, and the core
does the work (``core.multistart`` for poses, ``core.planner`` for trajectories).
Interfaces (relative names, node ``planner``):

- srv ``~/plan_pose``, ``~/plan_trajectory`` (nav_msgs/srv/GetPlan, poses in ``base_link``):
  the response Path holds the end-effector poses; an empty Path is a failure whose reason
  is logged and published on /diagnostics;
- sub ``state/plates`` geometry_msgs/PoseArray: the measured plates (state node), the
  start of plan_trajectory when ``start.header.frame_id`` is empty;
- sub, latched: ``leg_driver/locked_legs`` sensor_msgs/JointState: the legs the driver
  holds locked (names, held lengths); every request is planned with them locked;
- pub, latched: ``~/plates`` PoseArray, ``~/joint_trajectory`` JointTrajectory,
  ``~/plate_trajectory`` MultiDOFJointTrajectory, ``~/markers`` MarkerArray;
- pub ``/diagnostics``: every result, and the status (idle / busy) every diagnostics_period.

One plan at a time: both services share a reentrant callback group and a non-blocking
lock, so a request that arrives during a solve is answered at once, rejected as busy,
rather than waiting unseen in the executor's queue. Parameters, the measured-pose
subscription and the status timer have their own groups and keep running during a solve.

``python -m assembler_ros.nodes.planner --ros-args --params-file config/planner.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
import traceback
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import InertiaStamped, PoseArray
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from assembler_ros.core import multistart
from assembler_ros.core.config import AssemblerConfig, ConfigError
from assembler_ros.core.locks import LegLocks, onto_locks
from assembler_ros.core.opt import OptOptions, OptStatus
from assembler_ros.core.parameters import Param, Rule, Table, integer, number, one_of
from assembler_ros.core.plan_document import joint_trajectory
from assembler_ros.core.planner import METHODS, PlanSettings, PlanStatus, first_collision, plan
from assembler_ros.core.scene import Scene, SceneError, load_scene
from assembler_ros.core.trajectory import WAYPOINT_SPACING
from assembler_ros.core.transforms import transform_to_taa
from assembler_ros.core.trust_region import TrustRegionSettings
from assembler_ros.nodes.common import (
    LATCHED_QOS,
    STATE_QOS,
    TIMER_PERIOD_MAX,
    TIMER_PERIOD_MIN,
    BackgroundSpinner,
    diagnostic_array,
    diagnostic_status,
    log_at_level,
    run_node,
)
from assembler_ros.nodes.conversions import (
    ConversionError,
    apply_scene_markers,
    joint_trajectory_msg,
    markers_msg,
    path_msg,
    plate_trajectory_msg,
    plates_to_pose_array,
    pose_array_to_plates,
    pose_stamped_to_transform,
    scene_markers,
)
from assembler_ros.nodes.parameters import ParameterNode, ValidatedParameters

_TRUST = TrustRegionSettings()
_OPT = OptOptions()

#: The node's own parameters (ValidatedParameters declares assembler_config and payload.* first).
PARAMETERS = Table(
    Param(
        "method",
        "string",
        "auto",
        "-",
        "plan_trajectory: naive, trust, or auto (naive first, the trust region "
        "when naive is not valid, force-valid and behaved)",
        one_of(METHODS),
    ),
    Param(
        "enforce_force_max",
        "bool",
        _OPT.enforce_force_max,
        "-",
        "plan_pose: |leg force| <= f_max as an OPT constraint (a pose over f_max then fails)",
        Rule("must be true or false", lambda v: isinstance(v, bool)),
    ),
    Param(
        "opt.starts",
        "int",
        1,
        "-",
        "plan_pose: OPT starts (same-SP, reflected same-SP, SIK, random), the best valid wins",
        integer("must be an integer >= 1", 1),
    ),
    Param(
        "opt.max_iterations",
        "int",
        _OPT.max_iterations,
        "-",
        "plan_pose: IPOPT iterations over all refinement runs",
        integer("must be an integer > 0", 1),
    ),
    Param(
        "trust.eps_pos",
        "double",
        _TRUST.eps_pos,
        "m",
        "trust-region step bound on each plate's translation",
        number("must be a finite number > 0 (m)", above=0),
    ),
    Param(
        "trust.eps_rot",
        "double",
        _TRUST.eps_rot,
        "rad",
        "trust-region step bound on each plate's rotation",
        number("must lie in (0, pi] (rad)", above=0, high=math.pi),
    ),
    Param(
        "trust.lambda_force",
        "double",
        _TRUST.lambda_force,
        "-",
        "weight of the force terms (lambda_pose = 1 - lambda_force)",
        number("must lie in (0, 1]", above=0, high=1),
    ),
    Param(
        "trust.lambda_avg",
        "double",
        _TRUST.lambda_avg,
        "-",
        "weight of the average |force|",
        number("must be a finite number >= 0", low=0),
    ),
    Param(
        "trust.max_steps",
        "int",
        _TRUST.max_steps,
        "-",
        "step problems per trust-region attempt",
        integer("must be an integer > 0", 1),
    ),
    Param(
        "trust.path_force_tol",
        "double",
        _TRUST.path_force_tol,
        "N",
        "every dense waypoint within the endpoints' max |force| plus this",
        number("must be a finite number > 0 (N)", above=0),
    ),
    Param(
        "trust.step_headroom",
        "double",
        _TRUST.step_headroom,
        "N",
        "each step's max |force| held this far below the endpoints' max",
        number("must be a finite number >= 0 (N)", low=0),
    ),
    Param(
        "waypoint_spacing",
        "double",
        WAYPOINT_SPACING,
        "m",
        "largest leg motion between waypoints",
        number("must be a finite number > 0 (m)", above=0),
    ),
    Param(
        "scene_file",
        "string",
        "",
        "-",
        "obstacles and ground (YAML, msg_docs/scene.md), loaded when set and replacing the "
        "scene /planner/scene built; with a scene every plan is checked by the collision "
        "library, self-collision included; '' for none",
        Rule("must be a string", lambda v: isinstance(v, str)),
    ),
    Param(
        "clearance_min",
        "double",
        0.0,
        "m",
        "with a scene: the least distance a plan keeps between any two bodies",
        number("must be a finite number >= 0 (m)", low=0),
    ),
    Param(
        "lock_tolerance",
        "double",
        0.001,
        "m",
        "a locked leg's measured length may differ from its held length by this; a measured "
        "start is moved onto the locks",
        number("must be a finite number > 0 (m)", above=0),
    ),
    Param(
        "measured_pose_timeout",
        "double",
        0.5,
        "s",
        "a measured pose older than this is not the current one",
        number("must be a finite number > 0 (s)", above=0),
    ),
    Param(
        "diagnostics_period",
        "double",
        1.0,
        "s",
        "between status reports (a change applies from the next tick)",
        number(
            f"must lie in [{TIMER_PERIOD_MIN:g}, {TIMER_PERIOD_MAX:g}] (s)",
            low=TIMER_PERIOD_MIN,
            high=TIMER_PERIOD_MAX,
        ),
    ),
)

PLAN_RGBA = (0.3, 0.5, 0.9, 0.6)  # planned plates: translucent blue


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """A consistent snapshot of the parameters, taken once per request.

    config: the robot with the payload parameters applied; opt, starts: plan_pose's OPT;
    plan: plan_trajectory's method, spacing and trust-region settings; s for the rest.
    """

    config: AssemblerConfig
    opt: OptOptions
    starts: int
    plan: PlanSettings
    scene_file: str
    scene: Scene | None  # the scene_file's obstacles; None without one
    lock_tolerance: float
    measured_pose_timeout: float
    diagnostics_period: float


def planner_settings(values: dict[str, Any], config: AssemblerConfig) -> PlannerSettings:
    """Settings from parameter values; ConfigError naming the first bad parameter."""
    PARAMETERS.check(values)
    trust = dataclasses.replace(
        _TRUST,
        eps_pos=float(values["trust.eps_pos"]),
        eps_rot=float(values["trust.eps_rot"]),
        lambda_force=float(values["trust.lambda_force"]),
        lambda_avg=float(values["trust.lambda_avg"]),
        max_steps=values["trust.max_steps"],
        path_force_tol=float(values["trust.path_force_tol"]),
        step_headroom=float(values["trust.step_headroom"]),
    )
    return PlannerSettings(
        config=config,
        opt=dataclasses.replace(
            _OPT,
            enforce_force_max=values["enforce_force_max"],
            max_iterations=values["opt.max_iterations"],
        ),
        starts=values["opt.starts"],
        plan=PlanSettings(
            method=values["method"],
            spacing=float(values["waypoint_spacing"]),
            trust=trust,
            clearance_min=float(values["clearance_min"]),
        ),
        scene_file=values["scene_file"],
        scene=_scene_file(values["scene_file"]),
        lock_tolerance=float(values["lock_tolerance"]),
        measured_pose_timeout=float(values["measured_pose_timeout"]),
        diagnostics_period=float(values["diagnostics_period"]),
    )


def _scene_file(path: str) -> Scene | None:
    if not path:
        return None
    try:
        return load_scene(path)
    except SceneError as e:
        raise ConfigError(f"scene_file: {e}") from None


def locks_from_joint_state(msg: JointState, config: AssemblerConfig) -> LegLocks:
    """The driver's locked legs from its JointState (name[k] held at position[k], m);
    ValueError naming what is wrong (a repeated or unknown name, a missing, non-finite or
    out-of-stroke length)."""
    if len(msg.position) != len(msg.name):
        raise ValueError(f"{len(msg.name)} names but {len(msg.position)} positions")
    if len(set(msg.name)) != len(msg.name):
        raise ValueError(f"a name appears twice: {list(msg.name)}")
    return LegLocks.of(config, dict(zip(msg.name, (float(p) for p in msg.position))))


class RequestFailed(ValueError):
    """A request that cannot be served; the text says why, ``values`` go to /diagnostics."""

    def __init__(self, reason: str, values: dict[str, Any] | None = None):
        super().__init__(reason)
        self.values = values or {}


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A served request: the response path and its /diagnostics entry."""

    path: Path
    level: bytes
    message: str
    values: dict[str, Any]


class PlannerNode(ParameterNode):
    """The planner node.

    Keyword arguments go to rclpy's Node (context, parameter_overrides, ...).
    """

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("planner", **node_kwargs)
        self.params: ValidatedParameters[PlannerSettings] = ValidatedParameters(
            self, PARAMETERS, planner_settings
        )
        self._busy = threading.Lock()
        # (service, monotonic start) of the solve in progress
        self._running: tuple[str, float] | None = None
        self._measured: tuple[np.ndarray, float] | None = None  # (plates, monotonic receive time)
        # the driver's locked legs, or why its last message was refused (then no plans)
        self._locks: LegLocks | str = LegLocks()
        self._stats_lock = threading.Lock()
        self._counts = {"served": 0, "failed": 0, "rejected_busy": 0}
        self._last_result = "none"
        self._plates_pub = self.create_publisher(PoseArray, "~/plates", LATCHED_QOS)
        self._joint_trajectory_pub = self.create_publisher(
            JointTrajectory, "~/joint_trajectory", LATCHED_QOS
        )
        self._plate_trajectory_pub = self.create_publisher(
            MultiDOFJointTrajectory, "~/plate_trajectory", LATCHED_QOS
        )
        self._markers_pub = self.create_publisher(MarkerArray, "~/markers", LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        plans = ReentrantCallbackGroup()  # a request during a solve must run, to be told "busy"
        self.create_service(GetPlan, "~/plan_pose", self._on_plan_pose, callback_group=plans)
        self.create_service(
            GetPlan, "~/plan_trajectory", self._on_plan_trajectory, callback_group=plans
        )
        # The 50 Hz measured plates on a node of their own, spun by its own single-threaded
        # executor: on the multi-threaded one the solves need, rclpy's wait loop spins a core
        # at that rate (ros2/rclpy#1223). Same namespace; global remappings do not reach it.
        self._listener = Node(
            f"{self.get_name()}_measured_pose",
            namespace=self.get_namespace(),
            context=self.context,
            use_global_arguments=False,
        )
        self._measured_sub = self._listener.create_subscription(
            PoseArray, "state/plates", self._on_measured, STATE_QOS
        )
        listener_executor = SingleThreadedExecutor(context=self.context)
        listener_executor.add_node(self._listener)
        self._listener_spinner = BackgroundSpinner(
            listener_executor, "planner-measured-pose"
        ).start()
        self._locks_sub = self.create_subscription(
            JointState,
            "leg_driver/locked_legs",
            self._on_locked_legs,
            LATCHED_QOS,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        # the scene: scene_file's, then changed by /planner/scene; (scene_file it started from)
        self._scene_lock = threading.Lock()
        self._scene: tuple[str, Scene | None] = ("", None)
        self._plan_markers: list = []  # the last plan's, re-sent with every scene change
        self._scene_sub = self.create_subscription(
            MarkerArray,
            "~/scene",
            self._on_scene,
            STATE_QOS,
            callback_group=self._locks_sub.callback_group,
        )
        # the state node's identified payload, used while payload.source is measured
        self._payload_sub = self.create_subscription(
            InertiaStamped,
            "state/payload_estimate",
            self._on_payload_estimate,
            LATCHED_QOS,
            callback_group=self._locks_sub.callback_group,
        )
        self._timer = self.create_timer(
            self.params.settings.diagnostics_period,
            self._publish_status,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        self.get_logger().info(
            f"ready: {self.params.robot.num_sps} SPs, method "
            f"{self.params.settings.plan.method}, measured plates from "
            f"{self._measured_sub.topic_name}"
        )

    def destroy_node(self) -> None:
        self._listener_spinner.stop()
        self._listener.destroy_node()
        super().destroy_node()

    # -- measured pose --

    def _on_measured(self, msg: PoseArray) -> None:
        try:
            plates = pose_array_to_plates(
                msg, self.params.robot.num_sps, self._measured_sub.topic_name
            )
        except ConversionError as e:
            self.get_logger().warning(f"measured pose ignored: {e}", throttle_duration_sec=1.0)
            return
        self._measured = (plates, time.monotonic())

    # -- locked legs --

    def _on_locked_legs(self, msg: JointState) -> None:
        topic = self._locks_sub.topic_name
        try:
            locks = locks_from_joint_state(msg, self.params.robot)
        except ValueError as e:
            self._locks = f"{topic}: {e}"
            self.get_logger().error(f"locked legs refused, no plans until a valid set: {e}")
            return
        self._locks = locks
        self.get_logger().info(f"locked legs: {locks.describe(self.params.robot.num_sps)}")

    # -- scene --

    def _current_scene(self, settings: PlannerSettings) -> Scene | None:
        """The scene plans are checked against: scene_file's until /planner/scene changes
        it; a new scene_file replaces it."""
        with self._scene_lock:
            return self._synced_scene(settings)

    def _synced_scene(self, settings: PlannerSettings) -> Scene | None:
        if self._scene[0] != settings.scene_file:
            self._scene = (settings.scene_file, settings.scene)
        return self._scene[1]

    def _on_scene(self, msg: MarkerArray) -> None:
        settings = self.params.settings
        with self._scene_lock:
            self._synced_scene(settings)
            try:
                scene = apply_scene_markers(self._scene[1] or Scene(), msg)
            except ConversionError as e:
                self.get_logger().error(f"{self._scene_sub.topic_name} refused: {e}")
                return
            self._scene = (settings.scene_file, scene)
        self.get_logger().info(
            f"scene: {len(scene.obstacles)} obstacles ({', '.join(scene.names) or 'none'})"
        )
        self._publish_markers(self._plan_markers, scene)

    def _publish_markers(self, plan_markers: list, scene: Scene | None) -> None:
        self._plan_markers = plan_markers
        shown = [] if scene is None else scene_markers(scene, self.get_clock().now().to_msg())
        # a DELETEALL first in the scene's namespace: an obstacle removed leaves RViz too
        self._markers_pub.publish(MarkerArray(markers=plan_markers + shown))

    # -- measured payload --

    def _on_payload_estimate(self, msg: InertiaStamped) -> None:
        inertia = msg.inertia
        try:
            self.params.use_measured_payload(
                inertia.m, np.array([inertia.com.x, inertia.com.y, inertia.com.z])
            )
        except ValueError as e:
            self.get_logger().error(f"{self._payload_sub.topic_name} ignored: {e}")
            return
        self.get_logger().info(
            f"identified payload {inertia.m:.3f} kg received; planning with the "
            f"{self.params.payload_in_use}"
        )

    def _current_locks(self) -> LegLocks:
        locks = self._locks
        if isinstance(locks, str):
            raise RequestFailed(f"locked legs unknown ({locks}): planning refused")
        return locks

    def _measured_start(self, settings: PlannerSettings) -> np.ndarray:
        latest, topic = self._measured, self._measured_sub.topic_name
        if latest is None:
            raise RequestFailed(
                f"start: an empty header.frame_id asks for the current measured pose, "
                f"but none has arrived on {topic}"
            )
        age = time.monotonic() - latest[1]
        if age > settings.measured_pose_timeout:
            raise RequestFailed(
                f"start: the latest measured pose on {topic} is {age:.2f} s old "
                f"(measured_pose_timeout {settings.measured_pose_timeout:g} s)"
            )
        return latest[0]

    # -- services --

    def _on_plan_pose(
        self, request: GetPlan.Request, response: GetPlan.Response
    ) -> GetPlan.Response:
        response.plan = self._serve("plan_pose", lambda s: self._plan_pose(s, request))
        return response

    def _on_plan_trajectory(
        self, request: GetPlan.Request, response: GetPlan.Response
    ) -> GetPlan.Response:
        response.plan = self._serve("plan_trajectory", lambda s: self._plan_trajectory(s, request))
        return response

    def _serve(self, service: str, work: Callable[[PlannerSettings], Outcome]) -> Path:
        """Run one request if no other is running; report it; the Path to answer with."""
        if not self._busy.acquire(blocking=False):
            running = self._running[0] if self._running else "another request"
            self._report(
                service,
                "rejected_busy",
                Outcome(
                    Path(),
                    DiagnosticStatus.ERROR,
                    f"busy: {running} is running (one plan at a time); "
                    "ask again when it has finished",
                    {},
                ),
            )
            return Path()
        try:
            self._running = (service, time.monotonic())
            self._publish_status()
            try:
                outcome = work(self.params.settings)
            except RequestFailed as e:
                outcome = Outcome(Path(), DiagnosticStatus.ERROR, str(e), e.values)
            except (
                ValueError
            ) as e:  # malformed message (ConversionError) or the core refusing its input
                outcome = Outcome(Path(), DiagnosticStatus.ERROR, str(e), {})
            except (
                Exception
            ) as e:  # a bug must not take the node down: answer, log the traceback, keep serving
                self.get_logger().error(traceback.format_exc())
                outcome = Outcome(
                    Path(), DiagnosticStatus.ERROR, f"internal error: {type(e).__name__}: {e}", {}
                )
        finally:
            self._running = None
            self._busy.release()
        self._report(service, "served" if outcome.path.poses else "failed", outcome)
        self._publish_status()
        return outcome.path

    def _plan_pose(self, settings: PlannerSettings, request: GetPlan.Request) -> Outcome:
        goal = transform_to_taa(pose_stamped_to_transform(request.goal, "goal"))
        config = settings.config
        locks = self._current_locks()
        options = dataclasses.replace(settings.opt, locks=locks)
        result = multistart.solve(
            config, multistart.PoseRequest(goal, starts=settings.starts, options=options)
        )
        values = {
            "locked_legs": locks.describe(config.num_sps),
            "status": result.status.value,
            "start": result.start,
            "max_force_N": f"{result.max_force:.3f}",
            "force_max_N": f"{config.force_max:.3f}",
            "iterations": result.iterations,
            "solve_time_s": f"{result.solve_time:.4f}",
            "goal_taa": np.round(goal, 6).tolist(),
        }
        over = result.status is OptStatus.OVER_FORCE_MAX
        if not (
            result.status is OptStatus.OPTIMAL or (over and not settings.opt.enforce_force_max)
        ):
            raise RequestFailed(
                f"goal: {result.status.value}"
                + (f" ({', '.join(result.binding)})" if result.binding else ""),
                values,
            )
        plates = result.report.T_base_plate
        scene = self._current_scene(settings)
        if scene is not None:  # OPT keeps no clearance itself: its pose is checked
            hit = first_collision(config, plates[None], scene, settings.plan.clearance_min)
            if hit is not None:
                raise RequestFailed(f"goal: the optimal pose collides: {hit[1]}", values)
        stamp = self.get_clock().now().to_msg()
        self._plates_pub.publish(plates_to_pose_array(plates, stamp))
        self._publish_markers(
            markers_msg(
                config, plates, result.report.leg_forces, stamp, "plan", PLAN_RGBA
            ).markers,
            scene,
        )
        message = (
            f"{result.status.value}: max |force| {result.max_force:.1f} N "
            f"(f_max {config.force_max:.1f} N), "
            f"{1e3 * result.solve_time:.0f} ms"
        )
        return Outcome(
            path_msg(plates[-1:], stamp),
            DiagnosticStatus.WARN if over else DiagnosticStatus.OK,
            message,
            values,
        )

    def _plan_trajectory(self, settings: PlannerSettings, request: GetPlan.Request) -> Outcome:
        goal = transform_to_taa(pose_stamped_to_transform(request.goal, "goal"))
        config = settings.config
        locks = self._current_locks()
        if request.start.header.frame_id == "":
            start, start_text = self._measured_start(settings), "measured"
            start = onto_locks(config, start, locks, settings.lock_tolerance)
        else:
            start = transform_to_taa(pose_stamped_to_transform(request.start, "start"))
            start_text = str(np.round(start, 6).tolist())
        scene = self._current_scene(settings)
        result = plan(
            config, goal, start, dataclasses.replace(settings.plan, locks=locks, scene=scene)
        )
        values = {
            "locked_legs": locks.describe(config.num_sps),
            "status": result.status.value,
            "method": result.method,
            "start": start_text,
            "goal_taa": np.round(goal, 6).tolist(),
            "planning_time_s": f"{result.planning_time:.3f}",
            "trust_iterations": result.trust_iterations,
        }
        if result.status is not PlanStatus.OK:
            raise RequestFailed(f"{result.status.value}: {result.reason}", values)
        arrays = joint_trajectory(result)
        path, m = result.path, result.metrics
        assert path is not None and m is not None  # an OK plan carries both
        values.update(
            waypoints=len(arrays.times),
            duration_s=f"{arrays.times[-1]:.3f}",
            max_force_N=f"{m.max_force:.3f}",
            max_force_ends_N=f"{m.max_force_ends:.3f}",
            behaved=m.behaved,
            force_valid=m.force_valid,
            energy_J=f"{m.energy:.3f}",
        )
        stamp = self.get_clock().now().to_msg()
        plates = path.plates
        self._plates_pub.publish(plates_to_pose_array(plates[-1], stamp))
        self._publish_markers(
            markers_msg(
                config, plates[-1], path.reports[-1].leg_forces, stamp, "plan", PLAN_RGBA
            ).markers,
            scene,
        )
        self._joint_trajectory_pub.publish(joint_trajectory_msg(arrays))
        self._plate_trajectory_pub.publish(plate_trajectory_msg(plates, arrays.times))
        message = (
            f"{result.method}: {result.reason}, {arrays.times[-1]:.1f} s, "
            f"max |force| {m.max_force:.1f} N, "
            f"planned in {result.planning_time:.2f} s"
        )
        level = DiagnosticStatus.OK if m.force_valid and m.behaved else DiagnosticStatus.WARN
        return Outcome(path_msg(plates[:, -1], stamp), level, message, values)

    # -- reporting --

    def _report(self, service: str, count: str, outcome: Outcome) -> None:
        with self._stats_lock:
            self._counts[count] += 1
            if count != "rejected_busy":
                self._last_result = f"{service}: {outcome.message}"
        log_at_level(self.get_logger(), outcome.level, f"{service}: {outcome.message}")
        status = diagnostic_status(
            outcome.level, f"{self.get_name()}: {service}", outcome.message, outcome.values
        )
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), status))

    def _publish_status(self) -> None:
        settings = self.params.settings
        period_ns = int(settings.diagnostics_period * 1e9)
        if (
            self._timer.timer_period_ns != period_ns
        ):  # a new diagnostics_period applies from the next tick
            self._timer.timer_period_ns = period_ns
        running, measured = self._running, self._measured
        message = (
            "idle"
            if running is None
            else f"busy: {running[0]} for {time.monotonic() - running[1]:.1f} s"
        )
        with self._stats_lock:
            values = {**self._counts, "last_result": self._last_result}
        values.update(
            method=settings.plan.method,
            payload_mass_kg=settings.config.payload_mass,
            payload=self.params.payload_in_use,
            measured_pose_age_s="none"
            if measured is None
            else f"{time.monotonic() - measured[1]:.3f}",
        )
        status = diagnostic_status(
            DiagnosticStatus.OK, f"{self.get_name()}: status", message, values
        )
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), status))


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, "planner", args)


if __name__ == "__main__":
    raise SystemExit(main())
