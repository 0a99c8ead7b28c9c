"""A payload other than the configured one, on the simulated robot (simulator process with
an 8 kg payload, leg_driver and state node in process at the configured 5 kg; private
network namespace): the load cells report one end-effector load of 3 kg, not 24 leg faults,
no contact is detected, and identifying the payload at three held poses finds the 8 kg,
which the model then carries (payload.source measured) and the mismatch is gone."""

import re
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import InertiaStamped
from rclpy.parameter import Parameter
from state_stack import WAIT, SimStack, single_threaded_harness
from std_srvs.srv import Trigger

from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.payload_id import identification_goals
from assembler_ros.core.same_sp import same_sp_init
from assembler_ros.nodes.common import LATCHED_QOS
from assembler_ros.sim.simulator import SimConfig

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TRUE_MASS = 8.0  # kg the simulated robot carries; the state node's model has 5 kg
MASS_TOL = 0.05  # kg: from three holds of 75 readings of 0.2 N noise (sigma ~0.005 kg)
COM_TOL = 0.005  # m, each identified component (the simulated payload acts at [0, 0, 0])
# kg: the mismatch read from 0.3 s of residuals (sigma 0.007 kg) and the message's rounding
MISMATCH_TOL = 0.05
HOLD = 2.6  # s held at each pose: settle 0.5 s + min_hold 1.5 s + margin


@pytest.fixture(scope="module")
def harness():
    yield from single_threaded_harness()


@pytest.fixture(scope="module")
def stack(harness, config):
    yield from SimStack.running(harness, config, SimConfig(payload_mass=TRUE_MASS, seed=5))


def test_a_payload_mismatch_is_one_end_effector_load_and_no_contact(stack):
    _, report = stack.wait_report(
        "state: load cells",
        lambda s: s.message.startswith("end effector: "),
        5.0,
        "the end-effector load",
    )
    assert report.level == DiagnosticStatus.WARN
    m = re.fullmatch(
        r"end effector: residuals fit an external load of ([\d.]+) N \(([\d.]+) kg if it is "
        r"weight\) on the end effector: payload mismatch or a steady contact; identify the "
        r"payload",
        report.message,
    )
    assert m, report.message
    assert abs(float(m[2]) - (TRUE_MASS - 5.0)) < MISMATCH_TOL
    assert abs(float(m[1]) - 9.81 * (TRUE_MASS - 5.0)) < 9.81 * MISMATCH_TOL
    assert not any(v.key.startswith("sp") for v in report.values)  # no leg named
    contact = stack.latest("state: contact")
    assert contact.level == DiagnosticStatus.OK
    assert not stack.stops.messages


def _hold_at(stack, config, taa):
    """Move the end effector to ``taa`` (the same-SP stack), hold it HOLD s."""
    start = same_sp_init(config, taa)
    assert start.accepted, taa
    stack.move(chain_leg_lengths(config, start.T_base_plate).ravel())
    time.sleep(HOLD)


def test_identification_at_three_poses_finds_the_payload_and_the_model_takes_it(stack, config):
    estimates = stack.harness.inbox(InertiaStamped, "/state/payload_estimate", LATCHED_QOS)
    stack.enable()
    ee = config.rest_plates()[-1]
    goals = identification_goals(ee, tilt=0.15)
    answer = stack.call(Trigger, "/state/identify_payload/start", Trigger.Request())
    assert answer.success, answer.message
    for goal in goals:
        _hold_at(stack, config, goal)
    answer = stack.call(Trigger, "/state/identify_payload/finish", Trigger.Request())
    print(f"\nidentified on the simulated robot: {answer.message}")
    assert answer.success, answer.message
    estimate = estimates.wait_for(lambda m: True, WAIT, "the payload estimate")
    assert abs(estimate.inertia.m - TRUE_MASS) < MASS_TOL
    com = np.array([estimate.inertia.com.x, estimate.inertia.com.y, estimate.inertia.com.z])
    assert np.max(np.abs(com)) < COM_TOL
    result = stack.state.set_parameters([Parameter("payload.source", value="measured")])[0]
    assert result.successful, result.reason
    assert abs(stack.state.params.settings.config.payload_mass - estimate.inertia.m) < 1e-12
    seen = len(stack.diagnostics.messages)
    stack.wait_report(
        "state: load cells",
        lambda s: s.level == DiagnosticStatus.OK,
        5.0,
        "the load cells agreeing with the identified payload",
        seen,
    )
