"""The state node in process (real rclpy, one private context, a multithreaded executor).

JointStates of known stacks (IK leg lengths, in shuffled joint order) must come back as
those stacks' plate poses; the load-cell check must read zero when the efforts are the
model's forces and WARN / ERROR when they are offset; a message with no pose (impossible
lengths, a missing or NaN joint) must give an ERROR and publish no pose.
"""

import itertools
import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from assembler_ros.core.joints import joint_names
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.statics import leg_forces
from assembler_ros.nodes.common import STATE_QOS
from assembler_ros.nodes.parameters import ValidatedParameters
from assembler_ros.nodes.state import PARAMETERS, StateNode

pytestmark = pytest.mark.ros

# m and rad: FK of IK lengths gives the stack back (FK converges to 1e-12 m in lengths)
POSE_TOL = 1e-6
WAIT = 5.0  # s for a pose or a diagnostic to arrive
QUIET = 0.3  # s after a rejection's diagnostic in which no pose may arrive
FORCE_WARN, FORCE_ERROR = 25.0, 75.0
FK_NAME, FORCES_NAME = "state: forward kinematics", "state: leg forces"

_stamps = itertools.count(1)


@pytest.fixture(scope="module")
def ros(harness):
    harness.node = harness.add(
        StateNode(
            context=harness.context,
            parameter_overrides=[
                Parameter("diagnostics_period", value=0.0001),  # every message reports
                Parameter("force_warn", value=FORCE_WARN),
                Parameter("force_error", value=FORCE_ERROR),
            ],
        )
    )
    harness.joint_states = harness.probe.create_publisher(JointState, "/joint_states", STATE_QOS)
    harness.plates = harness.inbox(PoseArray, "/state/plates", STATE_QOS)
    harness.end_effector = harness.inbox(PoseStamped, "/state/end_effector", STATE_QOS)
    harness.diagnostics = harness.inbox(DiagnosticArray, "/diagnostics", STATE_QOS)
    # Publisher and subscriptions matched before the first message goes out.
    deadline = time.monotonic() + WAIT
    while (
        harness.joint_states.get_subscription_count() == 0
        or harness.node.count_publishers("/joint_states") == 0
    ):
        assert time.monotonic() < deadline, "state node did not match the joint_states publisher"
        time.sleep(0.01)
    yield harness


def joint_state(config, lengths, efforts, rng=None) -> JointState:
    """A JointState with a fresh stamp; joints in a shuffled order when ``rng`` is given."""
    names = joint_names(config.num_sps)
    order = np.arange(len(names)) if rng is None else rng.permutation(len(names))
    k = next(_stamps)
    msg = JointState(
        name=[names[i] for i in order],
        position=np.ravel(lengths)[order].tolist(),
        velocity=[0.0] * len(names),
        effort=np.ravel(efforts)[order].tolist(),
    )
    msg.header.stamp = Time(sec=1000 + k, nanosec=k)
    return msg


def same_stamp(a: Time, b: Time) -> bool:
    return a.sec == b.sec and a.nanosec == b.nanosec


def stamp_text(t: Time) -> str:
    return f"{t.sec}.{t.nanosec:09d}"


def report(ros, name: str, msg: JointState) -> DiagnosticStatus:
    """The /diagnostics entry ``name`` made for JointState ``msg``."""
    text = stamp_text(msg.header.stamp)

    def mine(s):
        return s.name == name and any(
            v.key == "joint_state_stamp" and v.value == text for v in s.values
        )

    found = ros.diagnostics.wait_for(
        lambda m: any(mine(s) for s in m.status), WAIT, f"{name} for {text}"
    )
    return next(s for s in found.status if mine(s))


def value(status: DiagnosticStatus, key: str) -> str:
    return next(v.value for v in status.values if v.key == key)


def pose_error(pose, T):
    q = pose.orientation
    R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    dp = np.linalg.norm(
        [pose.position.x - T[0, 3], pose.position.y - T[1, 3], pose.position.z - T[2, 3]]
    )
    return float(dp), float(Rotation.from_matrix(R.T @ T[:3, :3]).magnitude())


def send_stack(ros, config, plates, offsets=0.0, rng=None) -> JointState:
    forces = leg_forces(config, plates)
    msg = joint_state(config, chain_leg_lengths(config, plates), forces + offsets, rng)
    ros.joint_states.publish(msg)
    return msg


def test_joint_state_of_a_known_stack_gives_its_plates_and_zero_force_difference(
    ros, config, random_valid_stack
):
    rng = np.random.default_rng(7)
    for _ in range(3):
        plates = random_valid_stack(rng)
        msg = send_stack(ros, config, plates, rng=rng)
        got = ros.plates.wait_for(
            lambda m, msg=msg: same_stamp(m.header.stamp, msg.header.stamp),
            WAIT,
            "the plate poses",
        )
        assert got.header.frame_id == "base_link" and len(got.poses) == config.num_sps + 1
        for pose, T in zip(got.poses, plates):
            dp, dr = pose_error(pose, T)
            assert dp < POSE_TOL and dr < POSE_TOL
        ee = ros.end_effector.wait_for(
            lambda m, msg=msg: same_stamp(m.header.stamp, msg.header.stamp),
            WAIT,
            "the end effector",
        )
        assert (
            ee.header.frame_id == "base_link" and max(pose_error(ee.pose, plates[-1])) < POSE_TOL
        )
        fk = report(ros, FK_NAME, msg)
        assert fk.level == DiagnosticStatus.OK
        forces = report(ros, FORCES_NAME, msg)
        assert forces.level == DiagnosticStatus.OK
        assert float(value(forces, "max_difference_N")) < 1e-6
        assert float(value(forces, "rms_difference_N")) < 1e-6


def test_node_latency_is_within_the_round_trip(ros, config, random_valid_stack):
    """The node's own latency (JointState received -> its plates published) is positive, within
    the probe's publish -> plates received for the same message, and what /diagnostics reports."""
    rng = np.random.default_rng(8)
    for _ in range(3):
        sent = time.time()
        msg = send_stack(ros, config, random_valid_stack(rng))
        ros.plates.wait_for(
            lambda m, msg=msg: same_stamp(m.header.stamp, msg.header.stamp),
            WAIT,
            "the plate poses",
        )
        round_trip = time.time() - sent
        fk = report(ros, FK_NAME, msg)
        latency = ros.node.latencies[-1]
        assert 0.0 < latency < round_trip
        assert float(value(fk, "latency_ms_max")) >= 1e3 * latency - 1e-3  # rounded to 1 us
        assert float(value(fk, "latency_ms_mean")) == pytest.approx(
            1e3 * np.mean(ros.node.latencies), abs=1e-3
        )


@pytest.mark.parametrize(
    "offset, level, rms",
    [
        (40.0, DiagnosticStatus.WARN, 40.0 / math.sqrt(24)),
        (-100.0, DiagnosticStatus.ERROR, 100.0 / math.sqrt(24)),
        (20.0, DiagnosticStatus.OK, 20.0 / math.sqrt(24)),
    ],
)
def test_offset_load_cell_is_reported_by_threshold(ros, config, offset, level, rms):
    offsets = np.zeros((config.num_sps, 6))
    offsets[2, 3] = offset
    msg = send_stack(ros, config, config.rest_plates(), offsets)
    forces = report(ros, FORCES_NAME, msg)
    assert forces.level == level
    assert float(value(forces, "max_difference_N")) == pytest.approx(abs(offset), abs=1e-6)
    assert float(value(forces, "rms_difference_N")) == pytest.approx(rms, abs=1e-6)
    assert value(forces, "worst_joint") == "sp2_leg3"


def _impossible(config):
    lengths = chain_leg_lengths(config, config.rest_plates())
    lengths[1, :2] = [
        0.30,
        1.00,
    ]  # legs 0 and 1 of SP 1 differ by more than their joints are apart
    return lengths, "SP 1: no pose"


def _missing(config):
    msg = joint_state(config, chain_leg_lengths(config, config.rest_plates()), np.zeros(24))
    k = msg.name.index("sp2_leg3")
    del msg.name[k], msg.position[k], msg.velocity[k], msg.effort[k]
    return msg, "missing joints ['sp2_leg3']"


def _nan(config):
    lengths = chain_leg_lengths(config, config.rest_plates())
    lengths[3, 5] = math.nan
    return lengths, "position of ['sp3_leg5'] is not finite"


def _negative(config):
    lengths = chain_leg_lengths(config, config.rest_plates())
    lengths[0, 0] = -0.4
    return lengths, "positive leg lengths"


@pytest.mark.parametrize(
    "make", [_impossible, _missing, _nan, _negative], ids=lambda f: f.__name__[1:]
)
def test_message_without_a_pose_is_an_error_and_publishes_no_pose(ros, config, make):
    bad, reason = make(config)
    msg = bad if isinstance(bad, JointState) else joint_state(config, bad, np.zeros(24))
    ros.joint_states.publish(msg)
    fk = report(ros, FK_NAME, msg)
    assert fk.level == DiagnosticStatus.ERROR and reason in fk.message
    time.sleep(QUIET)
    for inbox in (ros.plates, ros.end_effector):
        assert not any(same_stamp(m.header.stamp, msg.header.stamp) for m in inbox.messages)
    good = send_stack(
        ros, config, config.rest_plates()
    )  # the node recovers on the next good message
    ros.plates.wait_for(
        lambda m: same_stamp(m.header.stamp, good.header.stamp), WAIT, "a pose after the error"
    )
    assert report(ros, FK_NAME, good).level == DiagnosticStatus.OK


def test_missing_efforts_keep_the_pose_and_fail_the_load_cell_check(ros, config):
    msg = joint_state(config, chain_leg_lengths(config, config.rest_plates()), np.zeros(24))
    msg.effort = []
    ros.joint_states.publish(msg)
    ros.plates.wait_for(
        lambda m: same_stamp(m.header.stamp, msg.header.stamp), WAIT, "the plate poses"
    )
    forces = report(ros, FORCES_NAME, msg)
    assert forces.level == DiagnosticStatus.ERROR and "effort[] has 0 values" in forces.message


def test_bad_parameter_is_refused_with_a_reason(ros):
    for name, bad in (
        ("force_warn", 100.0),
        ("force_error", -1.0),
        ("payload.mass", -2.0),
        ("markers_period", 0.0),
    ):
        result = ros.node.set_parameters([Parameter(name, value=bad)])[0]
        assert not result.successful and name in result.reason
        assert ros.node.get_parameter(name).value != bad


def test_the_table_is_declared_and_described(ros):
    table = ValidatedParameters.declared(PARAMETERS)
    rclpy_own = {"use_sim_time", "start_type_description_service"}
    assert set(ros.node.list_parameters([], 0).names) - rclpy_own == set(table.names)
    warn, robot, mass = ros.node.describe_parameters(
        ["force_warn", "assembler_config", "payload.mass"]
    )
    assert warn.description == f"{table['force_warn'].description} [N]" and not warn.read_only
    assert (
        warn.additional_constraints == "must be a finite number > 0"
        and not warn.floating_point_range
    )
    assert robot.read_only and mass.additional_constraints == "must be a finite number >= 0 (kg)"
