"""The state node's load-cell work in process (real rclpy, one private context), on synthetic
JointStates of known stacks whose efforts are the statics plus offsets, noise, faults or an
external force: residuals and the end-effector wrench as published, calibration through the
service and the calibration file, the discrepancy monitor's diagnostics, the stop request
on a contact during a motion, and payload identification through its two services.

The messages carry synthetic stamps 20 ms apart (the leg driver's 50 Hz) and each is sent
once the node has published the last one's residuals: every time the node's cores measure
is the stamps', and none is lost, so the outcomes do not depend on this machine's load.
"""

import itertools
import math
import time

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import InertiaStamped, WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from state_stack import single_threaded_harness
from std_msgs.msg import String
from std_srvs.srv import Trigger

from assembler_ros.core.calibration import load_calibration
from assembler_ros.core.chain import compose
from assembler_ros.core.config import ConfigError
from assembler_ros.core.joints import joint_names
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.statics import leg_forces, wrench_in_frame
from assembler_ros.core.transforms import taa_to_transform, transform_to_taa
from assembler_ros.nodes.common import LATCHED_QOS, STATE_QOS
from assembler_ros.nodes.conversions import (
    ConversionError,
    effort_joint_state,
    inertia_stamped,
    raw_joint_values,
    wrench_stamped,
)
from assembler_ros.nodes.state import StateNode

pytestmark = pytest.mark.ros

NAMES = joint_names(4)
WAIT = 5.0  # s for a message, a diagnostic or a service answer
PERIOD = 0.02  # s between the synthetic stamps (50 Hz)
NOISE = 0.2  # N, the synthetic load cells' noise (the node's monitor.noise_std)
WIRE = 1e-3  # N, a reading's step on the CAN wire
RESIDUAL_TOL = 1e-6  # N: residuals of exact efforts are the statics' rounding
WRENCH_TOL = 1e-6  # N, N m: the end-effector wrench of exact efforts
SAMPLES = 100  # readings per calibration (the default)
# N: a calibrated offset within 5 standard errors (NOISE / sqrt(SAMPLES)) of the truth
OFFSET_TOL = 5 * NOISE / math.sqrt(SAMPLES) + WIRE
MASS_TOL = 0.05  # kg: identified from three holds of 75 readings of NOISE (sigma ~0.005 kg)
COM_TOL = 0.005  # m, each identified component (sigma ~1 mm)

_clock = itertools.count()


def stamp_now() -> Time:
    k = next(_clock)
    t = 1.7e9 + k * PERIOD
    sec = int(t)
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def stamp_text(t: Time) -> str:
    return f"{t.sec}.{t.nanosec:09d}"


class Feed:
    """A node under test, fed JointStates by a probe publisher; its outputs in inboxes."""

    def __init__(self, harness, node):
        self.harness, self.node = harness, node
        ns = node.get_namespace().rstrip("/")
        probe = harness.probe
        self.pub = probe.create_publisher(JointState, f"{ns}/joint_states", STATE_QOS)
        self.residuals = harness.inbox(JointState, f"{ns}/state/leg_force_residuals", STATE_QOS)
        self.wrenches = harness.inbox(WrenchStamped, f"{ns}/state/end_effector_wrench", STATE_QOS)
        self.diagnostics = harness.inbox(DiagnosticArray, "/diagnostics", STATE_QOS)
        self.stops = harness.inbox(String, "/leg_driver/stop_request", STATE_QOS)
        self.estimates = harness.inbox(InertiaStamped, f"{ns}/state/payload_estimate", LATCHED_QOS)
        self.ns = ns
        deadline = time.monotonic() + WAIT
        while self.pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the node did not subscribe to joint_states"
            time.sleep(0.01)

    def send(self, plates, efforts) -> JointState:
        msg = JointState(
            name=list(NAMES),
            position=chain_leg_lengths(self.node.params.robot, plates).ravel().tolist(),
            effort=np.ravel(efforts).tolist(),
        )
        msg.header.stamp = stamp_now()
        seen = len(self.residuals.messages)
        self.pub.publish(msg)
        # one at a time: a burst would overrun the depth-10 queue and lose messages
        self.residuals.wait_for(
            lambda m: m.header.stamp == msg.header.stamp, WAIT, "the message's residuals", seen
        )
        return msg

    def call(self, service: str) -> Trigger.Response:
        return self.harness.call(Trigger, f"{self.ns}/state/{service}", Trigger.Request(), WAIT)

    def report(self, name: str, predicate=lambda s: True, start: int = 0) -> DiagnosticStatus:
        """The first /diagnostics entry ``name`` from this node satisfying ``predicate``."""

        def match(s):
            return s.name == name and predicate(s)

        found = self.diagnostics.wait_for(
            lambda m: any(match(s) for s in m.status), WAIT, name, start
        )
        return next(s for s in found.status if match(s))


def value(status: DiagnosticStatus, key: str) -> str | None:
    return next((v.value for v in status.values if v.key == key), None)


def readings(config, plates, rng, offsets=0.0, external=None, true_config=None):
    """(24,) wire-rounded efforts: the statics (with ``external`` wrenches, of the
    ``true_config`` robot) plus offsets and noise."""
    truth = leg_forces(true_config or config, plates, external=external).ravel()
    return np.round((truth + offsets + rng.normal(0.0, NOISE, 24)) / WIRE) * WIRE


def end_effector_push(plates, force):
    """(4, 6) external wrenches: ``force`` (3,) N at plate 4's origin."""
    E = np.zeros((4, 6))
    E[3, 3:] = force
    E[3, :3] = np.cross(plates[4, :3, 3], force)
    return E


def motion(config, target, steps):
    """``steps`` stacks from rest to ``target`` (every SP's relative TAA interpolated)."""
    rest = config.rest_pose
    rel = np.array([np.linalg.solve(a, b) for a, b in zip(target[:-1], target[1:])])
    goal = np.array([transform_to_taa(T) for T in rel])
    return [
        compose(np.array([taa_to_transform(rest + s * (g - rest)) for g in goal]))
        for s in np.linspace(0.0, 1.0, steps)
    ]


@pytest.fixture(scope="module")
def harness():
    yield from single_threaded_harness()


@pytest.fixture(scope="module")
def calibration_path(tmp_path_factory):
    return tmp_path_factory.mktemp("calibration") / "load_cells.yaml"


@pytest.fixture(scope="module")
def feed(harness, calibration_path):
    node = harness.add(
        StateNode(
            context=harness.context,
            parameter_overrides=[
                Parameter("diagnostics_period", value=0.0001),  # every message reports
                Parameter("calibration_file", value=str(calibration_path)),
            ],
        )
    )
    return Feed(harness, node)


def test_residuals_are_efforts_less_the_model_and_nan_stays_nan(feed, config, random_valid_stack):
    plates = random_valid_stack(np.random.default_rng(1))
    offsets = np.zeros(24)
    offsets[5] = 3.0
    efforts = leg_forces(config, plates).ravel() + offsets
    efforts[17] = math.nan
    msg = feed.send(plates, efforts)
    got = feed.residuals.wait_for(
        lambda m: m.header.stamp == msg.header.stamp, WAIT, "the residuals"
    )
    assert list(got.name) == NAMES and not got.position and not got.velocity
    residual = np.array(got.effort)
    assert math.isnan(residual[17])
    residual[17] = 0.0
    offsets[17] = 0.0
    assert np.max(np.abs(residual - offsets)) < RESIDUAL_TOL
    cells = feed.report(
        "state: load cells",
        lambda s: value(s, "joint_state_stamp") == stamp_text(msg.header.stamp),
    )
    assert int(value(cells, "nonfinite sp2_leg5")) >= 1
    assert int(value(cells, "nonfinite_readings")) >= 1
    # no wrench without every residual
    time.sleep(0.1)
    assert not any(m.header.stamp == msg.header.stamp for m in feed.wrenches.messages)


def test_the_end_effector_wrench_is_the_push_in_its_own_frame(feed, config, random_valid_stack):
    plates = random_valid_stack(np.random.default_rng(2))
    E = end_effector_push(plates, np.array([12.0, -5.0, -30.0]))
    msg = feed.send(plates, leg_forces(config, plates, external=E))
    got = feed.wrenches.wait_for(
        lambda m: m.header.stamp == msg.header.stamp, WAIT, "the end-effector wrench"
    )
    assert got.header.frame_id == "end_effector"
    w = got.wrench
    want = wrench_in_frame(plates[-1], E[3])
    have = [w.torque.x, w.torque.y, w.torque.z, w.force.x, w.force.y, w.force.z]
    assert np.max(np.abs(np.array(have) - want)) < WRENCH_TOL


def test_an_offset_cell_is_flagged_naming_the_leg(feed, config):
    rng = np.random.default_rng(3)
    plates = config.rest_plates()
    seen = len(feed.diagnostics.messages)
    offsets = np.zeros(24)
    offsets[9] = 10.0
    for _ in range(30):  # 0.6 s of stamps, the hold is 0.3 s
        feed.send(plates, readings(config, plates, rng, offsets))
    cells = feed.report("state: load cells", lambda s: s.level != DiagnosticStatus.OK, start=seen)
    assert cells.level == DiagnosticStatus.WARN, cells.message
    assert cells.message.startswith("sp1_leg3: offset +") and "(threshold 1.2 N)" in cells.message
    assert value(cells, "sp1_leg3").startswith("offset (warn): sp1_leg3: offset +")


def test_calibration_brings_the_residuals_to_the_noise_and_writes_the_file(
    feed, config, calibration_path
):
    rng = np.random.default_rng(4)
    plates = config.rest_plates()
    offsets = rng.uniform(-20.0, 20.0, 24)
    feed.send(plates, readings(config, plates, rng, offsets))
    answer = feed.call("calibrate_load_cells")
    assert answer.success and answer.message == (
        "calibrating: collecting 100 readings at the held pose with payload 5.00 kg"
    )
    again = feed.call("calibrate_load_cells")
    assert not again.success and again.message.startswith("already calibrating: ")
    seen = len(feed.diagnostics.messages)
    for _ in range(SAMPLES + 5):
        feed.send(plates, readings(config, plates, rng, offsets))
    done = feed.report(
        "state: load-cell calibration", lambda s: value(s, "status") == "ok", start=seen
    )
    assert done.message.endswith(f", written to {calibration_path}")
    assert np.max(np.abs(feed.node.calibration.offsets - offsets)) < OFFSET_TOL
    assert float(value(done, "offset sp0_leg0")) == pytest.approx(offsets[0], abs=OFFSET_TOL)
    stored = load_calibration(calibration_path, NAMES)
    assert np.array_equal(stored.offsets, feed.node.calibration.offsets)
    assert stored.samples == SAMPLES and stored.payload_mass == 5.0
    # the residuals at rest are now noise only, and the monitor agrees again
    msgs = [feed.send(plates, readings(config, plates, rng, offsets)) for _ in range(20)]
    last = feed.residuals.wait_for(
        lambda m: m.header.stamp == msgs[-1].header.stamp, WAIT, "residuals"
    )
    assert np.max(np.abs(last.effort)) < 5 * NOISE + OFFSET_TOL
    cells = feed.report(
        "state: load cells",
        lambda s: value(s, "joint_state_stamp") == stamp_text(msgs[-1].header.stamp),
    )
    assert cells.level == DiagnosticStatus.OK


def test_the_robot_moving_aborts_a_calibration_and_keeps_the_offsets(feed, config):
    rng = np.random.default_rng(5)
    stacks = motion(config, config.rest_plates(), 2)
    before = feed.node.calibration.offsets.copy()
    feed.send(stacks[0], readings(config, stacks[0], rng))
    assert feed.call("calibrate_load_cells").success
    seen = len(feed.diagnostics.messages)
    feed.send(stacks[0], readings(config, stacks[0], rng))
    moved = compose(np.array([taa_to_transform(config.rest_pose + [0.001, 0, 0, 0, 0, 0])] * 4))
    feed.send(moved, readings(config, moved, rng))
    aborted = feed.report(
        "state: load-cell calibration",
        lambda s: value(s, "status") == "aborted",
        start=seen,
    )
    assert aborted.level == DiagnosticStatus.WARN
    assert aborted.message.startswith("calibration aborted after ")
    assert "the robot moved: " in aborted.message and "(still_tol 5.0 um)" in aborted.message
    assert np.array_equal(feed.node.calibration.offsets, before)


def test_a_calibration_that_cannot_be_written_is_applied_and_warned(
    feed, config, tmp_path, calibration_path
):
    rng = np.random.default_rng(9)
    plates = config.rest_plates()
    offsets = feed.node.calibration.offsets  # the true ones stay as calibrated before
    unwritable = tmp_path / "no such folder" / "cal.yaml"
    assert feed.node.set_parameters([Parameter("calibration_file", value=str(unwritable))])[
        0
    ].successful
    try:
        feed.send(plates, readings(config, plates, rng, offsets))
        assert feed.call("calibrate_load_cells").success
        seen = len(feed.diagnostics.messages)
        for _ in range(SAMPLES + 2):
            feed.send(plates, readings(config, plates, rng, offsets))
        done = feed.report(
            "state: load-cell calibration", lambda s: value(s, "status") == "ok", start=seen
        )
    finally:
        feed.node.set_parameters([Parameter("calibration_file", value=str(calibration_path))])
    assert done.level == DiagnosticStatus.WARN
    assert f"; not written to {unwritable}: " in done.message
    assert feed.node.calibration.message == done.message


def test_a_push_during_a_motion_requests_a_stop_and_none_without_it(
    feed, config, random_valid_stack
):
    rng = np.random.default_rng(6)
    stacks = motion(config, random_valid_stack(rng), 60)
    offsets = feed.node.calibration.offsets
    for _ in range(25):  # 0.5 s held still: the reference
        feed.send(stacks[0], readings(config, stacks[0], rng, offsets))
    seen = len(feed.stops.messages)
    for plates in stacks[:30]:
        feed.send(plates, readings(config, plates, rng, offsets))
    time.sleep(0.2)
    assert len(feed.stops.messages) == seen, "a stop request without a contact"
    pushed = []
    for plates in stacks[30:]:
        E = end_effector_push(plates, np.array([0.0, 0.0, -30.0]))
        pushed.append(feed.send(plates, readings(config, plates, rng, offsets, external=E)))
    stop = feed.stops.wait_for(lambda m: True, WAIT, "a stop request", start=seen)
    assert stop.data.startswith("contact: external force ") and stop.data.endswith(
        " N on the end effector (threshold 20.0 N) (from /state)"
    )
    force = float(stop.data.split()[3])
    assert abs(force - 30.0) < 3.0
    contact = feed.report("state: contact", lambda s: s.level == DiagnosticStatus.ERROR)
    # the second message over the threshold (0.04 s of stamps at 50 Hz) is the contact
    assert value(contact, "joint_state_stamp") == stamp_text(pushed[1].header.stamp)


def test_payload_identification_from_three_holds(feed, config, random_valid_stack):
    rng = np.random.default_rng(7)
    heavier = config.replace(payload_mass=8.0, payload_point=np.array([0.01, -0.02, 0.03]))
    offsets = feed.node.calibration.offsets
    refused = feed.call("identify_payload/finish")
    assert not refused.success and "call identify_payload/start first" in refused.message
    assert feed.call("identify_payload/start").success
    assert not feed.call("identify_payload/start").success
    for plates in (random_valid_stack(rng) for _ in range(3)):
        for _ in range(110):  # 2.2 s of stamps: 0.5 s settle + 1.5 s + margin
            feed.send(plates, readings(config, plates, rng, offsets, true_config=heavier))
    answer = feed.call("identify_payload/finish")
    assert answer.success, answer.message
    estimate = feed.estimates.wait_for(lambda m: True, WAIT, "the payload estimate")
    assert estimate.header.frame_id == "end_effector"
    assert abs(estimate.inertia.m - 8.0) < MASS_TOL
    com = [estimate.inertia.com.x, estimate.inertia.com.y, estimate.inertia.com.z]
    assert np.max(np.abs(np.array(com) - heavier.payload_point)) < COM_TOL
    assert estimate.inertia.ixx == 0.0
    payload = feed.report("state: payload", lambda s: value(s, "status") == "ok")
    assert int(value(payload, "poses")) == 3 and payload.message == answer.message
    # payload.source configured: the model keeps the configured payload
    assert feed.node.params.settings.config.payload_mass == 5.0


def test_a_session_without_holds_is_refused_naming_what_is_missing(feed):
    assert feed.call("identify_payload/start").success
    answer = feed.call("identify_payload/finish")
    assert not answer.success and answer.message == "no held poses: need at least one"
    payload = feed.report("state: payload", lambda s: value(s, "status") == "refused")
    assert payload.level == DiagnosticStatus.WARN


def test_bad_parameters_are_refused_naming_them(feed):
    for name, bad in (
        ("monitor.error_sigma", 5.0),  # below monitor.threshold_sigma
        ("monitor.noise_std", 0.0),
        ("contact.hold_time", -0.1),
        ("calibration.samples", 1),
        ("still_tol", math.nan),
    ):
        result = feed.node.set_parameters([Parameter(name, value=bad)])[0]
        assert not result.successful and name in result.reason, (name, result.reason)


# --- the calibration file at start --------------------------------------------------------


def _fresh(harness, namespace, file):
    return StateNode(
        context=harness.context,
        namespace=namespace,
        parameter_overrides=[Parameter("calibration_file", value=str(file))],
    )


def test_a_calibration_file_at_start_is_applied(harness, config, tmp_path):
    offsets = np.linspace(-5.0, 5.0, 24)
    path = tmp_path / "cal.yaml"
    doc = {
        "load_cell_offsets_N": dict(zip(NAMES, offsets.tolist())),
        "noise_std_N": dict.fromkeys(NAMES, 0.25),
        "samples": 100,
        "payload_mass_kg": 5.0,
        "stamp": 1.0,
    }
    path.write_text(yaml.safe_dump(doc))
    node = harness.add(_fresh(harness, "/loaded", path))
    f = Feed(harness, node)
    assert node.calibration.status == "ok" and np.array_equal(node.calibration.offsets, offsets)
    plates = config.rest_plates()
    msg = f.send(plates, leg_forces(config, plates).ravel() + offsets)
    got = f.residuals.wait_for(lambda m: m.header.stamp == msg.header.stamp, WAIT, "residuals")
    assert np.max(np.abs(got.effort)) < RESIDUAL_TOL


def test_a_missing_calibration_file_is_zero_offsets(harness, tmp_path):
    node = harness.add(_fresh(harness, "/missing", tmp_path / "none.yaml"))
    assert node.calibration.status == "none" and not np.any(node.calibration.offsets)
    assert "none.yaml not found" in node.calibration.message


def test_a_malformed_calibration_file_stops_the_node_naming_it(harness, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("load_cell_offsets_N: {sp0_leg0: 1.0}\n")
    with pytest.raises(ConfigError) as e:
        _fresh(harness, "/malformed", path)
    assert str(e.value).startswith(f"calibration_file: {path}: ")
    assert "\n" not in str(e.value)


def test_calibration_is_refused_before_any_joint_state(harness, tmp_path):
    node = harness.add(_fresh(harness, "/empty", ""))
    f = Feed(harness, node)
    answer = f.call("calibrate_load_cells")
    assert not answer.success and answer.message == "no joint states yet: no pose to calibrate at"
    assert not f.call("identify_payload/start").success


# --- the conversions the node uses ---------------------------------------------------------


def test_raw_joint_values_keep_nan_and_refuse_a_wrong_count():
    msg = JointState(name=["b", "a"], effort=[1.0, math.nan])
    got = raw_joint_values(msg, "effort", np.array([1, 0]))
    assert math.isnan(got[0]) and got[1] == 1.0
    msg.effort = [1.0]
    with pytest.raises(ConversionError, match=r"effort\[\] has 1 values for 2 joint names"):
        raw_joint_values(msg, "effort", np.array([1, 0]))


def test_wrench_and_inertia_messages_carry_their_frame_and_components():
    stamp = Time(sec=3, nanosec=4)
    w = wrench_stamped(np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), "end_effector", stamp)
    assert w.header.frame_id == "end_effector" and w.header.stamp == stamp
    assert (w.wrench.torque.x, w.wrench.torque.z, w.wrench.force.x, w.wrench.force.z) == (
        1.0,
        3.0,
        4.0,
        6.0,
    )
    i = inertia_stamped(8.0, np.array([0.01, -0.02, 0.03]), "end_effector", stamp)
    assert i.inertia.m == 8.0 and (i.inertia.com.x, i.inertia.com.y, i.inertia.com.z) == (
        0.01,
        -0.02,
        0.03,
    )
    assert i.inertia.ixx == i.inertia.iyy == i.inertia.izz == 0.0
    j = effort_joint_state(["a", "b"], np.array([0.5, math.nan]), stamp)
    assert j.name == ["a", "b"] and j.effort[0] == 0.5 and math.isnan(j.effort[1])
    assert not j.position and not j.velocity and j.header.stamp == stamp
