"""The planner node in process (real rclpy, one private context, a multithreaded executor).

Results are compared with the core run in the test on the same inputs (the solvers are
deterministic), malformed requests must come back empty with their reason on
/diagnostics while the node keeps serving, bad parameters are refused with a reason, and
a request during a solve is refused as busy while the parameter services still answer.
"""

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import InertiaStamped, PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from assembler_ros.cli import BENT_OVER_GOAL
from assembler_ros.core import multistart
from assembler_ros.core.config import ConfigError
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.plan_document import joint_names, joint_trajectory
from assembler_ros.core.planner import PlanSettings, plan
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.nodes.common import LATCHED_QOS, STATE_QOS
from assembler_ros.nodes.conversions import plates_to_pose_array, pose_stamped
from assembler_ros.nodes.parameters import ValidatedParameters
from assembler_ros.nodes.planner import PARAMETERS, PlannerNode, planner_settings

NODE_DEFAULTS = PARAMETERS.defaults()

pytestmark = pytest.mark.ros

POSE_TOL = 1e-9  # m and rad: a pose through a message (quaternion round trip) vs the core's
GOAL_TOL = 1e-6  # m and rad: the planned end effector is at the goal (NOTES.md validity)
CALL_TIMEOUT = 30.0  # s, one service call (solves here take well under a second)
SLOW_TIMEOUT = 90.0  # s, the deliberately long trust-region plan of the busy test
WAIT = 5.0  # s, a latched message or a diagnostic to arrive

GOAL = np.array(BENT_OVER_GOAL)
NEAR_START = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
NEAR_GOAL = np.array([0.1, 0.05, 1.95, 0.1, 0.0, 0.05])
FIG9_START = GOAL * [
    -1,
    -1,
    1,
    1,
    1,
    1,
]  # the opposite bent-over pose: seconds of trust-region work


@pytest.fixture(scope="module")
def ros(harness):
    harness.node = harness.add(
        PlannerNode(
            context=harness.context,
            parameter_overrides=[Parameter("diagnostics_period", value=0.1)],
        )
    )
    harness.diagnostics = harness.inbox(DiagnosticArray, "/diagnostics", STATE_QOS)
    harness.measured = harness.probe.create_publisher(PoseArray, "/state/plates", STATE_QOS)
    yield harness


def stamped(taa, frame="base_link") -> PoseStamped:
    msg = pose_stamped(
        taa_to_transform(np.asarray(taa, dtype=float)), stamp=PoseStamped().header.stamp
    )
    msg.header.frame_id = frame
    return msg


def request(goal, start=None) -> GetPlan.Request:
    req = GetPlan.Request(goal=goal if isinstance(goal, PoseStamped) else stamped(goal))
    if start is not None:
        req.start = start if isinstance(start, PoseStamped) else stamped(start)
    return req


def pose_matrix(pose) -> np.ndarray:
    q = pose.orientation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return T


def pose_error(pose, T: np.ndarray) -> tuple[float, float]:
    """(m, rad) between a geometry_msgs/Pose and a (4, 4) transform."""
    M = pose_matrix(pose)
    return (
        float(np.linalg.norm(M[:3, 3] - T[:3, 3])),
        float(Rotation.from_matrix(M[:3, :3].T @ T[:3, :3]).magnitude()),
    )


def late_message(ros, msg_type, topic):
    """The latched message a subscriber joining now receives."""
    return ros.inbox(msg_type, topic, LATCHED_QOS).wait_for(
        lambda m: True, WAIT, f"latched {topic}"
    )


def diagnostic(ros, name: str, predicate, what: str, after: int = 0) -> DiagnosticStatus:
    """The first /diagnostics entry ``name`` satisfying ``predicate`` among messages after index
    ``after``."""
    msg = ros.diagnostics.wait_for(
        lambda m: any(s.name == name and predicate(s) for s in m.status), WAIT, what, after
    )
    return next(s for s in msg.status if s.name == name and predicate(s))


def set_parameter(ros, name, value):
    client = AsyncParameterClient(ros.probe, "planner")
    assert client.wait_for_services(timeout_sec=WAIT)
    return ros.result(
        client.set_parameters([Parameter(name, value=value)]), WAIT, f"set {name}"
    ).results[0]


# --- good requests ---------------------------------------------------------------------


def test_plan_pose_returns_the_goal_and_latches_the_optimal_plates(ros, config):
    response = ros.call(GetPlan, "/planner/plan_pose", request(GOAL), CALL_TIMEOUT)
    assert len(response.plan.poses) == 1
    assert response.plan.header.frame_id == "base_link"
    dp, dr = pose_error(response.plan.poses[-1].pose, taa_to_transform(GOAL))
    assert dp < GOAL_TOL and dr < GOAL_TOL

    expected = multistart.solve(config, multistart.PoseRequest(GOAL)).report.T_base_plate
    plates = late_message(ros, PoseArray, "/planner/plates")  # a subscriber joining after the call
    assert plates.header.frame_id == "base_link" and len(plates.poses) == config.num_sps + 1
    for pose, T in zip(plates.poses, expected):
        assert max(pose_error(pose, T)) < POSE_TOL
    markers = late_message(ros, MarkerArray, "/planner/markers").markers
    assert [m.type for m in markers] == [Marker.CYLINDER] * (config.num_sps + 1) + [
        Marker.LINE_LIST
    ]
    assert len(markers[-1].points) == len(markers[-1].colors) == 2 * 6 * config.num_sps


def test_plan_trajectory_from_an_explicit_start_latches_the_plan(ros, config):
    response = ros.call(
        GetPlan, "/planner/plan_trajectory", request(NEAR_GOAL, NEAR_START), CALL_TIMEOUT
    )
    result = plan(config, NEAR_GOAL, NEAR_START, PlanSettings(method="auto"))
    expected = joint_trajectory(result)
    plates = result.path.plates
    assert len(response.plan.poses) == len(plates) > 2
    for pose, T in zip(response.plan.poses, plates[:, -1]):
        assert pose.header.frame_id == "base_link"
        assert max(pose_error(pose.pose, T)) < POSE_TOL
    assert max(pose_error(response.plan.poses[-1].pose, taa_to_transform(NEAR_GOAL))) < GOAL_TOL

    jt = late_message(ros, JointTrajectory, "/planner/joint_trajectory")
    assert jt.joint_names == joint_names(config.num_sps) and len(jt.joint_names) == 24
    assert len(jt.points) == len(expected.times)
    np.testing.assert_allclose(
        [p.positions for p in jt.points], expected.positions, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        [p.velocities for p in jt.points], expected.velocities, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose([p.effort for p in jt.points], expected.efforts, rtol=0, atol=1e-9)
    times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in jt.points]
    np.testing.assert_allclose(times, expected.times, rtol=0, atol=1e-9)

    multi = late_message(ros, MultiDOFJointTrajectory, "/planner/plate_trajectory")
    assert multi.joint_names == [f"plate{i}" for i in range(1, config.num_sps + 1)]
    last = multi.points[-1].transforms
    for t, T in zip(last, plates[-1, 1:]):
        assert np.allclose(
            [t.translation.x, t.translation.y, t.translation.z], T[:3, 3], atol=POSE_TOL
        )
    final = late_message(ros, PoseArray, "/planner/plates")
    for pose, T in zip(final.poses, plates[-1]):
        assert max(pose_error(pose, T)) < POSE_TOL


def test_plan_trajectory_from_the_measured_pose_and_not_from_a_stale_one(ros, config):
    rest = config.rest_plates()
    timer = ros.probe.create_timer(
        0.05,
        lambda: ros.measured.publish(
            plates_to_pose_array(rest, ros.probe.get_clock().now().to_msg())
        ),
    )
    try:
        ros.diagnostics.wait_for(
            lambda m: any(
                s.name == "planner: status"
                and any(v.key == "measured_pose_age_s" and v.value != "none" for v in s.values)
                for s in m.status
            ),
            WAIT,
            "the planner to receive a measured pose",
        )
        empty = PoseStamped()  # header.frame_id "": start from the current measured pose
        response = ros.call(
            GetPlan, "/planner/plan_trajectory", request(NEAR_GOAL, empty), CALL_TIMEOUT
        )
    finally:
        ros.probe.destroy_timer(timer)
    assert len(response.plan.poses) > 2
    assert max(pose_error(response.plan.poses[0].pose, rest[-1])) < POSE_TOL
    assert max(pose_error(response.plan.poses[-1].pose, taa_to_transform(NEAR_GOAL))) < GOAL_TOL

    timeout = ros.node.get_parameter("measured_pose_timeout").value
    seen = len(ros.diagnostics.messages)
    time.sleep(1.5 * timeout)
    stale = ros.call(
        GetPlan, "/planner/plan_trajectory", request(NEAR_GOAL, PoseStamped()), CALL_TIMEOUT
    )
    assert stale.plan.poses == []
    diagnostic(
        ros,
        "planner: plan_trajectory",
        lambda s: s.level == DiagnosticStatus.ERROR and "s old" in s.message,
        "the stale-pose rejection",
        seen,
    )


# --- malformed requests ----------------------------------------------------------------


def edited(taa, edit) -> PoseStamped:
    """stamped(taa) after ``edit(pose)`` spoils its pose."""
    msg = stamped(taa)
    edit(msg.pose)
    return msg


def _scale_quaternion(pose, s):
    q = pose.orientation
    q.x, q.y, q.z, q.w = (s * v for v in (q.x, q.y, q.z, q.w))


MALFORMED = {
    "nan_position": (
        "plan_pose",
        lambda: request(edited(GOAL, lambda p: setattr(p.position, "y", math.nan))),
        "goal.pose: position",
    ),
    "non_unit_quaternion": (
        "plan_pose",
        lambda: request(edited(GOAL, lambda p: _scale_quaternion(p, 1.01))),
        "not 1 within",
    ),
    "nan_quaternion": (
        "plan_pose",
        lambda: request(edited(GOAL, lambda p: setattr(p.orientation, "x", math.nan))),
        "goal.pose.orientation: quaternion",
    ),
    "wrong_frame": ("plan_pose", lambda: request(stamped(GOAL, "map")), "frame_id is 'map'"),
    "unreachable": ("plan_pose", lambda: request([3.0, 0.0, 4.0, 0.0, 0.0, 0.0]), "reach"),
    "unreachable_trajectory": (
        "plan_trajectory",
        lambda: request([3.0, 0.0, 4.0, 0.0, 0.0, 0.0], NEAR_START),
        "goal_infeasible",
    ),
    "start_wrong_frame": (
        "plan_trajectory",
        lambda: request(NEAR_GOAL, stamped(NEAR_START, "odom")),
        "start: header.frame_id is 'odom'",
    ),
    "start_nan": (
        "plan_trajectory",
        lambda: request(
            NEAR_GOAL, edited(NEAR_START, lambda p: setattr(p.position, "z", math.nan))
        ),
        "start.pose: position",
    ),
    "no_measured_pose": (
        "plan_trajectory",
        lambda: request(NEAR_GOAL, PoseStamped()),
        "measured pose",
    ),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_request_is_refused_with_its_reason_and_the_node_keeps_serving(ros, case):
    service, make, reason = MALFORMED[case]
    seen = len(ros.diagnostics.messages)
    response = ros.call(GetPlan, f"/planner/{service}", make(), CALL_TIMEOUT)
    assert response.plan.poses == []
    diagnostic(
        ros,
        f"planner: {service}",
        lambda s: s.level == DiagnosticStatus.ERROR and reason in s.message,
        f"the {case} rejection naming {reason!r}",
        seen,
    )
    good = ros.call(GetPlan, "/planner/plan_pose", request(GOAL), CALL_TIMEOUT)
    assert len(good.plan.poses) == 1


# --- parameters ------------------------------------------------------------------------

BAD_PARAMETERS = [
    ("method", "fast"),
    ("payload.mass", -1.0),
    ("payload.mass", math.nan),
    ("payload.point", [0.0, 0.1]),
    ("payload.point", [0.0, math.inf, 0.0]),
    ("trust.eps_pos", 0.0),
    ("trust.eps_rot", 3.5),
    ("trust.lambda_force", 0.0),
    ("trust.lambda_force", 1.5),
    ("trust.lambda_avg", -0.1),
    ("opt.max_iterations", 0),
    ("trust.max_steps", -3),
    ("assembler_config", "/elsewhere/robot.yaml"),
]


@pytest.mark.parametrize(
    "name, value", BAD_PARAMETERS, ids=[f"{n}={v}" for n, v in BAD_PARAMETERS]
)
def test_bad_parameter_is_refused_with_a_reason(ros, name, value):
    before = ros.node.get_parameter(name).value
    result = set_parameter(ros, name, value)
    assert not result.successful and name in result.reason
    assert ros.node.get_parameter(name).value == before


@pytest.mark.parametrize(
    "name, value",
    [
        ("enforce_force_max", "yes"),
        ("opt.starts", 2.5),
        ("method", None),
        ("trust.max_steps", True),
    ],
)
def test_settings_refuse_values_of_the_wrong_type(config, name, value):
    """Over ROS, rclpy's type check refuses these first; the settings refuse them on their own
    too."""
    with pytest.raises(ConfigError, match=rf"^{name}: "):
        planner_settings({**NODE_DEFAULTS, name: value}, config)


def test_the_table_is_declared_and_described_over_the_parameter_services(ros):
    """What ``ros2 param list`` and ``ros2 param describe`` show: every entry of the table,
    with its description, range and read_only."""
    table = ValidatedParameters.declared(PARAMETERS)
    rclpy_own = {"use_sim_time", "start_type_description_service"}
    assert set(ros.node.list_parameters([], 0).names) - rclpy_own == set(table.names)
    client = AsyncParameterClient(ros.probe, "planner")
    assert client.wait_for_services(timeout_sec=WAIT)
    got = ros.result(
        client.describe_parameters(["trust.eps_rot", "assembler_config", "opt.starts"]),
        WAIT,
        "describe",
    ).descriptors
    rot, robot, starts = got
    assert rot.description.startswith(
        table["trust.eps_rot"].description
    ) and rot.description.endswith("[rad]")
    assert (rot.floating_point_range[0].from_value, rot.floating_point_range[0].to_value) == (
        0.0,
        math.pi,
    )
    assert rot.additional_constraints == "must lie in (0, pi] (rad)" and not rot.read_only
    assert (
        robot.read_only and not starts.read_only and not starts.integer_range
    )  # ">= 1": no upper end


def test_good_parameter_is_applied_to_the_next_request(ros):
    assert set_parameter(ros, "payload.mass", 0.0).successful
    try:
        assert ros.node.params.settings.config.payload_mass == 0.0
    finally:
        assert set_parameter(ros, "payload.mass", 5.0).successful


# --- one plan at a time ----------------------------------------------------------------


def test_request_while_busy_is_refused_and_the_node_stays_responsive(ros):
    assert set_parameter(ros, "method", "trust").successful
    try:
        seen = len(ros.diagnostics.messages)
        slow = ros.call_async(GetPlan, "/planner/plan_trajectory", request(GOAL, FIG9_START))
        diagnostic(
            ros,
            "planner: status",
            lambda s: s.message.startswith("busy: plan_trajectory"),
            "the planner to report busy",
            seen,
        )
        refused = ros.call(GetPlan, "/planner/plan_pose", request(GOAL), CALL_TIMEOUT)
        assert refused.plan.poses == []
        diagnostic(
            ros,
            "planner: plan_pose",
            lambda s: (
                s.level == DiagnosticStatus.ERROR and s.message.startswith("busy: plan_trajectory")
            ),
            "the busy rejection",
            seen,
        )
        client = AsyncParameterClient(ros.probe, "planner")
        got = ros.result(
            client.get_parameters(["method"]), WAIT, "a parameter read during the solve"
        )
        assert got.values[0].string_value == "trust"
        assert not slow.done(), (
            "the long plan ended before the checks: they did not run during a solve"
        )
        done = ros.result(slow, SLOW_TIMEOUT, "the long plan")
        assert len(done.plan.poses) > 2
    finally:
        assert set_parameter(ros, "method", "auto").successful


def test_a_diagnostics_period_that_overflows_the_timer_is_refused(config):
    """diagnostics_period 1e12 s passed the rules and killed the planner: int64 ns overflow."""
    with pytest.raises(ConfigError, match=r"diagnostics_period: must lie in \[0.01, 3600\] \(s\)"):
        planner_settings({**NODE_DEFAULTS, "diagnostics_period": 1e12}, config)


# --- locked legs from the leg driver -------------------------------------------------------

LOCK_TOL = 1e-6  # m: a locked leg in the planned pose


def publisher(ros, msg_type, topic, qos):
    """One publisher per topic for the module: destroying one while the harness spins races
    its executor (rclpy's InvalidHandle on the publisher's event handlers)."""
    cache = ros.__dict__.setdefault("publishers", {})
    if topic not in cache:
        cache[topic] = ros.probe.create_publisher(msg_type, topic, qos)
    return cache[topic]


def publish_locks(ros, names, lengths, refused=False):
    """Latch a locked-legs message as the driver does; wait until the node has taken it
    (or, ``refused``, has refused it)."""
    pub = publisher(ros, JointState, "/leg_driver/locked_legs", LATCHED_QOS)
    pub.publish(JointState(name=list(names), position=[float(v) for v in lengths]))
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        locks = ros.node._locks
        if isinstance(locks, str) == refused and (
            refused or locks.names(4) == dict(zip(names, lengths))
        ):
            return
        time.sleep(0.02)
    raise AssertionError(f"the planner did not take the locked legs {list(names)}")


def test_the_planner_plans_with_the_legs_the_driver_holds_locked(ros, config):
    held = float(chain_leg_lengths(config, config.rest_plates())[1, 3])
    try:
        publish_locks(ros, ["sp1_leg3"], [held])
        n = len(ros.diagnostics.messages)
        response = ros.call(GetPlan, "/planner/plan_pose", request(NEAR_GOAL), CALL_TIMEOUT)
        assert len(response.plan.poses) == 1
        status = diagnostic(ros, "planner: plan_pose", lambda s: True, "plan_pose result", n)
        values = {v.key: v.value for v in status.values}
        assert values["locked_legs"] == f"sp1_leg3={held:.4f} m"
        plates = late_message(ros, PoseArray, "/planner/plates")
        stack = np.array([pose_matrix(p) for p in plates.poses])
        assert abs(chain_leg_lengths(config, stack)[1, 3] - held) <= LOCK_TOL

        publish_locks(ros, ["sp1_leg3", "sp1_leg3"], [held, held], refused=True)
        n = len(ros.diagnostics.messages)
        response = ros.call(GetPlan, "/planner/plan_pose", request(NEAR_GOAL), CALL_TIMEOUT)
        assert len(response.plan.poses) == 0
        status = diagnostic(ros, "planner: plan_pose", lambda s: True, "refused plan", n)
        assert status.message.startswith("locked legs unknown") and "twice" in status.message
    finally:
        publish_locks(ros, [], [])  # nothing locked for the other tests


# --- the identified payload ------------------------------------------------------------

MEASURED_MASS = 8.0  # kg, an identified payload other than the configured 5 kg
MEASURED_COM = (0.01, -0.02, 0.05)  # m, end-effector frame


def publish_estimate(ros, mass, com):
    """Latch a payload estimate as the state node does."""
    msg = InertiaStamped()
    msg.header.frame_id = "end_effector"
    msg.inertia.m = float(mass)
    msg.inertia.com.x, msg.inertia.com.y, msg.inertia.com.z = (float(c) for c in com)
    publisher(ros, InertiaStamped, "/state/payload_estimate", LATCHED_QOS).publish(msg)


def payload_of(ros):
    c = ros.node.params.settings.config
    return c.payload_mass, tuple(c.payload_point)


def wait_for_payload(ros, expected):
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline and payload_of(ros) != expected:
        time.sleep(0.02)
    assert payload_of(ros) == expected


def test_the_planner_plans_with_the_identified_payload_only_when_told_to(ros, config):
    configured = (config.payload_mass, tuple(config.payload_point))
    publish_estimate(ros, MEASURED_MASS, MEASURED_COM)
    try:
        time.sleep(0.5)  # the estimate arrives and is recorded ...
        assert payload_of(ros) == configured  # ... but payload.source is configured
        assert set_parameter(ros, "payload.source", "measured").successful
        assert payload_of(ros) == (MEASURED_MASS, MEASURED_COM)
        assert ros.node.params.payload_in_use.startswith("measured payload 8.000 kg")
        assert len(ros.call(GetPlan, "/planner/plan_pose", request(GOAL), CALL_TIMEOUT).plan.poses)
        heavier = config.replace(payload_mass=MEASURED_MASS, payload_point=np.array(MEASURED_COM))
        expected = multistart.solve(heavier, multistart.PoseRequest(GOAL)).report.T_base_plate
        plates = late_message(ros, PoseArray, "/planner/plates")
        for pose, T in zip(plates.poses, expected):
            assert max(pose_error(pose, T)) < POSE_TOL

        # a bad estimate is refused and the last good one stays in use
        publish_estimate(ros, math.nan, MEASURED_COM)
        time.sleep(0.5)
        assert payload_of(ros) == (MEASURED_MASS, MEASURED_COM)
        publish_estimate(ros, 2.0, (0.0, 0.0, 0.1))
        wait_for_payload(ros, (2.0, (0.0, 0.0, 0.1)))
    finally:
        assert set_parameter(ros, "payload.source", "configured").successful
    assert payload_of(ros) == configured
    assert not set_parameter(ros, "payload.source", "identified").successful


# --- the scene ----------------------------------------------------------------------------

SWEEP_START = np.array([0.45, 0.0, 1.75, 0.0, 0.45, 0.0])
SWEEP_GOAL = np.array([-0.45, 0.0, 1.75, 0.0, -0.45, 0.0])
# a ball the end-effector plate of the naive sweep passes through (test/core/test_planner.py)
BALL_CENTRE = (-0.1, 0.17, 1.96)


def scene_marker(action, diameter=0.06):
    from geometry_msgs.msg import Point, Pose, Quaternion, Vector3

    m = Marker(ns="test", id=0, type=Marker.SPHERE, action=action)
    m.header.frame_id = "base_link"
    m.pose = Pose(position=Point(x=BALL_CENTRE[0], y=BALL_CENTRE[1], z=BALL_CENTRE[2]))
    m.pose.orientation = Quaternion(w=1.0)
    m.scale = Vector3(x=diameter, y=diameter, z=diameter)
    return m


def publish_scene(ros, *markers, names):
    pub = publisher(ros, MarkerArray, "/planner/scene", STATE_QOS)
    deadline = time.monotonic() + WAIT
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)  # a volatile message before discovery would be lost
    pub.publish(MarkerArray(markers=list(markers)))
    while time.monotonic() < deadline:
        scene = ros.node._scene[1]
        if scene is not None and scene.names == tuple(names):
            return
        time.sleep(0.02)
    raise AssertionError(f"the planner did not take the scene {names}")


def test_the_planner_checks_its_plans_against_the_scene_it_is_sent(ros):
    assert set_parameter(ros, "method", "naive").successful
    try:
        publish_scene(ros, scene_marker(Marker.ADD), names=["test/0"])
        n = len(ros.diagnostics.messages)
        response = ros.call(
            GetPlan, "/planner/plan_trajectory", request(SWEEP_GOAL, SWEEP_START), CALL_TIMEOUT
        )
        assert len(response.plan.poses) == 0
        status = diagnostic(ros, "planner: plan_trajectory", lambda s: True, "refusal", n)
        assert (
            status.message.startswith("collision: waypoint ")
            and "obstacle test/0" in status.message
        )
        # the scene is echoed in the planner's markers (the last plan's kept)
        shown = late_message(ros, MarkerArray, "/planner/markers").markers
        balls = [m for m in shown if m.ns == "plan/scene" and m.type == Marker.SPHERE]
        assert len(balls) == 1 and abs(balls[0].scale.x - 0.06) < 1e-12

        publish_scene(ros, Marker(action=Marker.DELETEALL), names=[])
        response = ros.call(
            GetPlan, "/planner/plan_trajectory", request(SWEEP_GOAL, SWEEP_START), CALL_TIMEOUT
        )
        assert len(response.plan.poses) > 1  # nothing in the way now (self-collision checked)
    finally:
        assert set_parameter(ros, "method", "auto").successful
        ros.node._scene = ("", None)  # no scene for the other tests


def test_a_scene_file_that_does_not_load_is_refused_with_its_reason(ros, tmp_path):
    bad = tmp_path / "scene.yaml"
    bad.write_text("obstacles:\n  - {name: ball, sphere: [0.0], position: [0, 0, 1]}\n")
    result = set_parameter(ros, "scene_file", str(bad))
    assert (
        not result.successful
        and result.reason.startswith("scene_file: ")
        and "ball" in result.reason
    )
    assert not set_parameter(ros, "clearance_min", -0.01).successful
