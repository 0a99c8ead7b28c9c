"""Messages <-> numpy (assembler_ros.nodes.conversions): no node, message objects only."""

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Pose, PoseArray, Quaternion
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker

from assembler_ros.can.legs import LEG_NAMES, NUM_LEGS
from assembler_ros.core.plan_document import JointTrajectoryArrays, joint_names
from assembler_ros.core.statics import leg_forces, leg_joints
from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.control import Snapshot
from assembler_ros.driver.cycle_timing import TimingStats
from assembler_ros.driver.goals import Goal, GoalState
from assembler_ros.driver.safety import Action, Condition, Level, Mode
from assembler_ros.driver.trajectory import TrajectoryError
from assembler_ros.nodes.conversions import (
    QUATERNION_TOL,
    ConversionError,
    driver_diagnostics,
    driver_trajectory,
    duration_msg,
    force_rgba,
    goal_status_array,
    joint_order,
    joint_trajectory_msg,
    joint_values,
    leg_joint_state,
    linear_leg_move,
    markers_msg,
    path_msg,
    plate_frame,
    plate_trajectory_msg,
    plates_to_pose_array,
    pose_array_to_plates,
    pose_stamped,
    pose_stamped_to_transform,
    pose_to_transform,
    quaternion_to_matrix,
    transforms_to_poses,
)

ROUND_TRIP_TOL = 1e-12  # a transform through a Pose and back
STAMP = Time(sec=42, nanosec=7)


@pytest.fixture
def stack(random_valid_stack):
    return random_valid_stack(np.random.default_rng(3))


def test_pose_round_trip_keeps_the_transform(stack):
    for pose, T in zip(transforms_to_poses(stack), stack):
        q = pose.orientation
        assert math.isclose(math.hypot(q.x, q.y, q.z, q.w), 1.0, abs_tol=1e-15)
        np.testing.assert_allclose(pose_to_transform(pose, "p"), T, rtol=0, atol=ROUND_TRIP_TOL)


def test_rotation_by_pi_round_trips():
    T = np.diag([1.0, -1.0, -1.0, 1.0])  # pi about x: the bent-over end effector's orientation
    np.testing.assert_allclose(
        pose_to_transform(transforms_to_poses(T[None])[0], "p"), T, atol=ROUND_TRIP_TOL
    )


def test_quaternion_within_tolerance_is_accepted_as_its_unit_rotation():
    s = 1.0 + 0.5 * QUATERNION_TOL
    R = quaternion_to_matrix(
        Quaternion(x=0.0, y=0.0, z=s * math.sin(0.3), w=s * math.cos(0.3)), "q"
    )
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert math.isclose(math.atan2(R[1, 0], R[0, 0]), 0.6, abs_tol=1e-12)


@pytest.mark.parametrize(
    "q, words",
    [
        ((0.0, 0.0, 0.0, 1.0 + 3 * QUATERNION_TOL), "has norm"),
        ((0.0, 0.0, 0.0, 0.0), "has norm 0"),
        ((0.5, 0.5, 0.5, 0.5 * 1.01), "has norm"),
        ((math.nan, 0.0, 0.0, 1.0), "not finite"),
        ((0.0, math.inf, 0.0, 1.0), "not finite"),
    ],
)
def test_bad_quaternion_is_an_error_naming_it(q, words):
    with pytest.raises(ConversionError, match=rf"^goal\.pose\.orientation: .*{words}"):
        pose_to_transform(
            Pose(orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])), "goal.pose"
        )


def test_nan_position_is_an_error_naming_it():
    pose = transforms_to_poses(np.eye(4)[None])[0]
    pose.position.z = math.nan
    with pytest.raises(
        ConversionError, match=r"^start\.pose: position \[0\.0, 0\.0, nan\] is not finite"
    ):
        pose_to_transform(pose, "start.pose")


def test_pose_stamped_must_be_in_base_link(stack):
    msg = pose_stamped(stack[-1], STAMP)
    assert msg.header.frame_id == "base_link" and msg.header.stamp == STAMP
    np.testing.assert_allclose(
        pose_stamped_to_transform(msg, "goal"), stack[-1], atol=ROUND_TRIP_TOL
    )
    for frame in ("", "map", "/base_link"):
        msg.header.frame_id = frame
        with pytest.raises(
            ConversionError, match=rf"^goal: header.frame_id is '{frame}', expected 'base_link'"
        ):
            pose_stamped_to_transform(msg, "goal")


def test_pose_array_round_trip_and_checks(config, stack):
    msg = plates_to_pose_array(stack, STAMP)
    assert msg.header.frame_id == "base_link" and len(msg.poses) == config.num_sps + 1
    np.testing.assert_allclose(
        pose_array_to_plates(msg, config.num_sps, "m"), stack, atol=ROUND_TRIP_TOL
    )
    short = PoseArray(header=msg.header, poses=msg.poses[:-1])
    with pytest.raises(ConversionError, match=r"4 poses, expected 5"):
        pose_array_to_plates(short, config.num_sps, "m")
    msg.poses[2].orientation.w = 2.0
    with pytest.raises(ConversionError, match=r"^m\.poses\[2\]\.orientation: "):
        pose_array_to_plates(msg, config.num_sps, "m")


def test_path_carries_one_stamped_pose_per_waypoint(stack):
    path = path_msg(stack, STAMP)
    assert path.header.frame_id == "base_link" and len(path.poses) == len(stack)
    for p, T in zip(path.poses, stack):
        assert p.header.frame_id == "base_link" and p.header.stamp == STAMP
        np.testing.assert_allclose(pose_to_transform(p.pose, "p"), T, atol=ROUND_TRIP_TOL)


@pytest.mark.parametrize(
    "t, sec, nanosec",
    [
        (0.0, 0, 0),
        (0.5, 0, 500_000_000),
        (1.9999999999, 2, 0),
        (12.000000001, 12, 1),
        (3.9999999996, 4, 0),
    ],
)
def test_duration_never_carries_a_full_second_in_nanosec(t, sec, nanosec):
    d = duration_msg(t)
    assert (d.sec, d.nanosec) == (sec, nanosec)


def test_joint_trajectory_carries_the_arrays(config):
    rng = np.random.default_rng(0)
    k, m = 5, 6 * config.num_sps
    arrays = JointTrajectoryArrays(
        joint_names(config.num_sps),
        np.cumsum(rng.uniform(0.1, 1.0, k)),
        rng.uniform(0.4, 0.58, (k, m)),
        rng.normal(size=(k, m)),
        rng.normal(size=(k, m)),
    )
    msg = joint_trajectory_msg(arrays)
    assert msg.joint_names == arrays.joint_names and len(msg.points) == k
    np.testing.assert_array_equal([p.positions for p in msg.points], arrays.positions)
    np.testing.assert_array_equal([p.velocities for p in msg.points], arrays.velocities)
    np.testing.assert_array_equal([p.effort for p in msg.points], arrays.efforts)
    times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
    np.testing.assert_allclose(times, arrays.times, rtol=0, atol=1e-9)


def test_plate_trajectory_carries_every_moving_plate(config, stack):
    plates = np.array([config.rest_plates(), stack])
    msg = plate_trajectory_msg(plates, np.array([0.0, 2.5]))
    assert msg.joint_names == [plate_frame(i) for i in range(1, config.num_sps + 1)]
    assert [p.time_from_start.sec for p in msg.points] == [0, 2]
    for point, stack_k in zip(msg.points, plates):
        assert len(point.transforms) == config.num_sps
        for t, T in zip(point.transforms, stack_k[1:]):
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = (
                t.translation.x,
                t.translation.y,
                t.translation.z,
            )
            pose.orientation = t.rotation
            np.testing.assert_allclose(pose_to_transform(pose, "t"), T, atol=ROUND_TRIP_TOL)


@pytest.mark.parametrize(
    "ratio, rgba",
    [
        (0.0, (0, 1, 0, 1)),
        (0.5, (1, 1, 0, 1)),
        (1.0, (1, 0, 0, 1)),
        (3.0, (1, 0, 0, 1)),
        (0.25, (0.5, 1, 0, 1)),
        (math.nan, (0.5, 0.5, 0.5, 1)),
    ],
)
def test_force_colour_goes_green_yellow_red(ratio, rgba):
    assert force_rgba(ratio) == pytest.approx(rgba)


def test_markers_draw_plates_and_legs_coloured_by_force(config, stack):
    forces = leg_forces(config, stack)
    forces[1, 2] = config.force_max * 1.2  # one leg over the limit: red
    msg = markers_msg(config, stack, forces, STAMP, "plan", (0.1, 0.2, 0.3, 0.4))
    plates, legs = msg.markers[:-1], msg.markers[-1]
    assert [(m.ns, m.id, m.type) for m in plates] == [
        ("plan/plates", i, Marker.CYLINDER) for i in range(config.num_sps + 1)
    ]
    for m, T in zip(plates, stack):
        assert m.header.frame_id == "base_link" and m.header.stamp == STAMP
        np.testing.assert_allclose(pose_to_transform(m.pose, "m"), T, atol=ROUND_TRIP_TOL)
    assert (legs.ns, legs.type) == ("plan/legs", Marker.LINE_LIST)
    bottom, top = leg_joints(config, stack)
    points = np.array([[p.x, p.y, p.z] for p in legs.points]).reshape(config.num_sps, 6, 2, 3)
    np.testing.assert_allclose(points[..., 0, :], bottom, atol=1e-15)
    np.testing.assert_allclose(points[..., 1, :], top, atol=1e-15)
    colors = np.array([[c.r, c.g, c.b, c.a] for c in legs.colors]).reshape(config.num_sps, 6, 2, 4)
    assert np.all(colors[..., 0, :] == colors[..., 1, :])  # both ends of a leg alike
    np.testing.assert_allclose(colors[1, 2, 0], (1, 0, 0, 1))
    expected = [force_rgba(abs(f) / config.force_max) for f in forces.ravel()]
    np.testing.assert_allclose(colors[..., 0, :].reshape(-1, 4), expected)


def _joint_state(names, position, effort=None):
    return JointState(
        name=list(names), position=list(position), effort=[] if effort is None else list(effort)
    )


def test_joint_values_are_reordered_by_name_and_extra_joints_ignored():
    names = joint_names(4)
    shuffled = names[::-1] + ["gripper"]
    msg = _joint_state(shuffled, [float(names.index(n)) if n in names else 99.0 for n in shuffled])
    order = joint_order(msg, names)
    np.testing.assert_array_equal(joint_values(msg, "position", order, names), np.arange(24.0))


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda m: (m.name.pop(5), m.position.pop(5)), r"missing joints \['sp0_leg5'\]"),
        (lambda m: m.name.__setitem__(1, "sp0_leg0"), r"joint 'sp0_leg0' appears twice"),
    ],
)
def test_joint_order_refuses_missing_and_repeated_names(edit, words):
    names = joint_names(4)
    msg = _joint_state(names, np.full(24, 0.45))
    edit(msg)
    with pytest.raises(ConversionError, match=words):
        joint_order(msg, names)


def test_joint_values_refuse_nan_and_wrong_lengths():
    names = joint_names(4)
    msg = _joint_state(names, np.full(24, 0.45), np.zeros(23))
    order = joint_order(msg, names)
    with pytest.raises(ConversionError, match=r"effort\[\] has 23 values for 24 joint names"):
        joint_values(msg, "effort", order, names)
    msg.position[7] = math.nan
    with pytest.raises(ConversionError, match=r"position of \['sp1_leg1'\] is not finite"):
        joint_values(msg, "position", order, names)


def test_linear_leg_move_runs_the_furthest_leg_at_the_speed():
    start, goal = np.full(24, 0.45), np.full(24, 0.45)
    goal[5] += 0.02
    goal[9] -= 0.01
    names = [f"sp{i // 6}_leg{i % 6}" for i in range(24)]
    msg = linear_leg_move(names, start, goal, 0.01)
    assert list(msg.joint_names) == names and len(msg.points) == 2
    first, last = msg.points
    assert (first.time_from_start.sec, first.time_from_start.nanosec) == (0, 0)
    assert last.time_from_start.sec + 1e-9 * last.time_from_start.nanosec == pytest.approx(
        2.0
    )  # 0.02 m at 0.01 m/s
    assert list(first.positions) == start.tolist() and list(last.positions) == goal.tolist()
    assert (
        not first.velocities and not last.velocities
    )  # positions only: the driver interpolates linearly


# --- leg driver ------------------------------------------------------------------------

DRIVER = DriverConfig()


def test_driver_trajectory_round_trips_the_arrays(config):
    rng = np.random.default_rng(1)
    k, m = 4, 6 * config.num_sps
    arrays = JointTrajectoryArrays(
        joint_names(config.num_sps),
        np.array([0.0, 0.25, 1.5, 3.000000001]),
        rng.uniform(0.4, 0.58, (k, m)),
        rng.normal(size=(k, m)),
        rng.normal(size=(k, m)),
    )
    names, points = driver_trajectory(joint_trajectory_msg(arrays), DRIVER)
    assert names == arrays.joint_names
    np.testing.assert_allclose([p.time_from_start for p in points], arrays.times, atol=1e-9)
    np.testing.assert_array_equal([p.positions for p in points], arrays.positions)
    np.testing.assert_array_equal([p.velocities for p in points], arrays.velocities)
    assert all(p.accelerations == [] for p in points)  # none sent: none read


def test_driver_trajectory_hands_nan_on_for_the_driver_to_refuse():
    msg = linear_leg_move(list(LEG_NAMES), np.full(24, 0.45), np.full(24, 0.46), 0.01)
    msg.points[1].positions[3] = math.nan
    _, points = driver_trajectory(msg, DRIVER)
    assert math.isnan(points[1].positions[3]) and points[0].positions[3] == 0.45


def _trajectory(n, nanosec=0):
    return JointTrajectory(
        joint_names=list(LEG_NAMES),
        points=[
            JointTrajectoryPoint(
                positions=[0.45] * NUM_LEGS, time_from_start=Duration(sec=k, nanosec=nanosec)
            )
            for k in range(n)
        ],
    )


@pytest.mark.parametrize(
    "msg, words",
    [
        (_trajectory(0), r"^no points: a trajectory needs at least one$"),
        (
            _trajectory(DRIVER.trajectory_points_max + 1, nanosec=1_000_000_000),
            rf"^{DRIVER.trajectory_points_max + 1} points, more than trajectory_points_max",
        ),  # counted before a point is read
        (
            _trajectory(3, nanosec=1_000_000_000),
            r"^point 0: time_from_start.nanosec 1000000000 is not below 1e9$",
        ),
    ],
    ids=["empty", "too-many", "nanosec"],
)
def test_driver_trajectory_refuses_malformed_messages(msg, words):
    with pytest.raises(TrajectoryError, match=words):
        driver_trajectory(msg, DRIVER)


def test_leg_joint_state_carries_the_legs_and_nan():
    positions, velocities = np.linspace(0.4, 0.5, NUM_LEGS), np.zeros(NUM_LEGS)
    velocities[2] = math.nan  # carried as it is: the node decides what is publishable
    msg = leg_joint_state(42.5, positions, velocities, np.arange(NUM_LEGS, dtype=float))
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (42, 500_000_000)
    assert msg.name == list(LEG_NAMES)
    np.testing.assert_array_equal(msg.position, positions)
    np.testing.assert_array_equal(msg.velocity, velocities)
    np.testing.assert_array_equal(msg.effort, np.arange(NUM_LEGS))
    assert list(leg_joint_state(1.0, positions, velocities, None).effort) == []


GOALS = (
    Goal(bytes(range(16)), GoalState.SUCCEEDED, 1700000000.25, "reached the goal"),
    Goal(bytes(range(16, 32)), GoalState.EXECUTING, 1700000010.5, "executing"),
)


def test_goal_status_array_round_trips_ids_stamps_and_states():
    msg = goal_status_array(GOALS)
    assert len(msg.status_list) == len(GOALS)
    stamps = [(1700000000, 250_000_000), (1700000010, 500_000_000)]
    for status, goal, stamp in zip(msg.status_list, GOALS, stamps):
        assert bytes(status.goal_info.goal_id.uuid) == goal.goal_id
        # an epoch float resolves about 0.24 us: the nanoseconds are that close
        assert status.goal_info.stamp.sec == stamp[0]
        assert status.goal_info.stamp.nanosec == pytest.approx(stamp[1], abs=1000)
        assert status.status == int(goal.state)
    assert goal_status_array(()).status_list == []


def _snapshot(**changes):
    legs = np.full(NUM_LEGS, 0.45)
    fields = dict(
        mode=Mode.HOLD,
        latch=None,
        conditions=(),
        positions=legs,
        velocities=np.zeros(NUM_LEGS),
        forces=np.zeros(NUM_LEGS),
        states=np.zeros(NUM_LEGS, dtype=int),
        feedback_stamp=1.0,
        setpoints=legs,
        setpoint_velocities=np.zeros(NUM_LEGS),
        setpoint_stamp=1.0,
        hold=legs,
        goals=(),
        trajectory=None,
        last_rejection="",
        counters={"frames_sent": 7, "bus_errors": 0},
        revision=3,
    )
    return Snapshot(**{**fields, **changes})


TIMING = TimingStats(
    cycles=500,
    window=100,
    rate_hz=99.5,
    jitter_p50=1e-4,
    jitter_p99=2e-3,
    jitter_max=3e-3,
    work_p99=1e-3,
    overruns=2,
)


def _diagnostics(snap):
    msg = driver_diagnostics(snap, "virtual:test", TIMING, DRIVER.bus_load, STAMP)
    assert msg.header.stamp == STAMP
    assert [s.name for s in msg.status] == [
        "leg_driver: safety",
        "leg_driver: trajectory",
        "leg_driver: can bus",
    ]
    assert all(s.hardware_id == "virtual:test" for s in msg.status)
    return [(s.level, s.message, {v.key: v.value for v in s.values}) for s in msg.status]


def test_driver_diagnostics_when_all_is_well():
    safety, trajectory, bus = _diagnostics(_snapshot())
    assert safety == (DiagnosticStatus.OK, "hold", {"mode": "hold", "latched": ""})
    assert trajectory == (DiagnosticStatus.OK, "none received", {})
    level, message, values = bus
    assert level == DiagnosticStatus.OK and message == DRIVER.bus_load.describe()
    assert values["rate_hz_achieved"] == "99.50" and values["overruns"] == "2"
    assert (values["jitter_p50_ms"], values["jitter_p99_ms"]) == ("0.100", "2.000")
    assert (values["frames_sent"], values["bus_errors"]) == ("7", "0")
    assert values["bus_load_percent"] == f"{100 * DRIVER.bus_load.load:.2f}"


def test_driver_diagnostics_carry_the_latch_conditions_goals_and_rejection():
    latch = Condition(Level.ERROR, Action.QUICK_STOP, "leg 3 overload")
    warn = Condition(Level.WARN, Action.NONE, "leg 5 slow")
    snap = _snapshot(
        mode=Mode.QUICK_STOPPED,
        latch=latch,
        conditions=(warn,),
        goals=GOALS,
        last_rejection="trajectory rejected: no points",
    )
    safety, trajectory, _ = _diagnostics(snap)
    assert safety[0] == DiagnosticStatus.ERROR and safety[1] == snap.message
    assert safety[2] == {
        "mode": "quick_stopped",
        "latched": "leg 3 overload",
        "condition 0": "WARN none: leg 5 slow",
    }
    assert trajectory[:2] == (DiagnosticStatus.WARN, "trajectory rejected: no points")
    assert trajectory[2] == {
        "00010203-0405-0607-0809-0a0b0c0d0e0f": "SUCCEEDED: reached the goal",
        "10111213-1415-1617-1819-1a1b1c1d1e1f": "EXECUTING: executing",
    }
    _, latest, _ = _diagnostics(_snapshot(goals=GOALS))
    assert latest[:2] == (DiagnosticStatus.OK, "executing")  # the latest goal's text


# --- scenes from RViz markers -----------------------------------------------------------


def _scene_marker(ns, id_, type_, scale, position=(0.5, 0.0, 1.0), action=None):
    from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
    from visualization_msgs.msg import Marker

    m = Marker(ns=ns, id=id_, type=type_, action=Marker.ADD if action is None else action)
    m.header.frame_id = "base_link"
    m.pose = Pose(position=Point(x=position[0], y=position[1], z=position[2]))
    m.pose.orientation = Quaternion(w=1.0)
    m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
    return m


def test_scene_markers_follow_rviz_add_delete_deleteall_and_round_trip():
    from builtin_interfaces.msg import Time
    from visualization_msgs.msg import Marker, MarkerArray

    from assembler_ros.core.scene import Scene
    from assembler_ros.nodes.conversions import apply_scene_markers, scene_markers

    box = _scene_marker("walls", 1, Marker.CUBE, (0.1, 1.0, 1.5))
    ball = _scene_marker("balls", 0, Marker.SPHERE, (0.2, 0.2, 0.2), (0.0, 0.6, 1.2))
    post = _scene_marker("posts", 3, Marker.CYLINDER, (0.1, 0.1, 1.0), (-0.6, 0.0, 0.5))
    scene = apply_scene_markers(Scene(ground=0.0), MarkerArray(markers=[box, ball, post]))
    assert scene.names == ("walls/1", "balls/0", "posts/3") and scene.ground == 0.0
    kinds = {o.name: (o.kind, o.dimensions) for o in scene.obstacles}
    assert kinds == {
        "walls/1": ("box", (0.1, 1.0, 1.5)),
        "balls/0": ("sphere", (0.1,)),
        "posts/3": ("cylinder", (1.0, 0.05)),
    }
    # what the planner echoes reads back as the same obstacles
    echoed = scene_markers(scene, Time())
    assert echoed[0].action == Marker.DELETEALL and echoed[-1].text == "ground"
    again = apply_scene_markers(Scene(), MarkerArray(markers=echoed[1:-1]))
    for a, b in zip(again.obstacles, scene.obstacles):
        assert (a.kind, a.dimensions) == (b.kind, b.dimensions)
        np.testing.assert_allclose(a.T_base_obstacle, b.T_base_obstacle, atol=1e-12)
    # ADD again replaces, DELETE removes (an unknown one: nothing), DELETEALL empties
    bigger = _scene_marker("balls", 0, Marker.SPHERE, (0.4, 0.4, 0.4))
    gone = _scene_marker("walls", 1, Marker.CUBE, (1, 1, 1), action=Marker.DELETE)
    unknown = _scene_marker("walls", 9, Marker.CUBE, (1, 1, 1), action=Marker.DELETE)
    scene = apply_scene_markers(scene, MarkerArray(markers=[bigger, gone, unknown]))
    assert scene.names == ("balls/0", "posts/3")
    assert scene.obstacles[0].dimensions == (0.2,)
    clear = Marker(action=Marker.DELETEALL)
    assert apply_scene_markers(scene, MarkerArray(markers=[clear])).names == ()


@pytest.mark.parametrize(
    "marker, words",
    [
        (lambda M: _scene_marker("a", 0, M.ARROW, (1, 1, 1)), "not CUBE, SPHERE or CYLINDER"),
        (lambda M: _scene_marker("a", 0, M.SPHERE, (0.1, 0.2, 0.1)), "scale x = y = z"),
        (lambda M: _scene_marker("a", 0, M.CYLINDER, (0.1, 0.2, 1)), "scale x = y"),
        (lambda M: _scene_marker("a", 0, M.CUBE, (0.0, 1, 1)), "a/0"),
    ],
)
def test_a_scene_marker_that_cannot_be_an_obstacle_is_refused_naming_it(marker, words):
    from visualization_msgs.msg import Marker, MarkerArray

    from assembler_ros.core.scene import Scene
    from assembler_ros.nodes.conversions import ConversionError, apply_scene_markers

    with pytest.raises(ConversionError, match="scene marker a/0") as e:
        apply_scene_markers(Scene(), MarkerArray(markers=[marker(Marker)]))
    assert words in str(e.value)
    other = _scene_marker("a", 0, Marker.CUBE, (1, 1, 1))
    other.header.frame_id = "map"
    with pytest.raises(ConversionError, match="frame 'map'"):
        apply_scene_markers(Scene(), MarkerArray(markers=[other]))
