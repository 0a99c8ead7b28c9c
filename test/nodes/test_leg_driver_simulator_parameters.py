"""The leg driver's own simulator process from its parameters: the payload it carries
(``simulate_payload_*``, fixed at start) and the load-cell faults injected at run time
(``simulate_spiked_legs``, ``simulate_external_force*``) (assembler_ros.nodes.leg_driver;
private network namespace)."""

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from test_leg_driver_node import context, stack, statics_at  # noqa: F401 - the fixtures

from assembler_ros.core.chain import compose
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.statics import gravity_wrench, leg_forces
from assembler_ros.core.transforms import apply

pytestmark = [pytest.mark.ros, pytest.mark.usefixtures("leak_check")]
# N: the simulator's statics vs the test's, each at its own FK of the same wire-rounded lengths
FK_TOL = 1e-6
NOISE_TOL = 1.5  # N: 7 sigma of the simulator's 0.2 N load-cell noise


def test_the_simulator_process_carries_the_payload_it_is_given(stack, config):  # noqa: F811
    point = [0.0, 0.02, 0.08]
    s = stack(simulate_payload_mass=8.0, simulate_payload_point=point)
    lengths = np.round(s.sim.positions(), 6)
    carried = config.replace(payload_mass=8.0, payload_point=np.array(point))
    np.testing.assert_allclose(s.sim.true_forces(), statics_at(carried, lengths), atol=FK_TOL)
    result = s.node.set_parameters([Parameter("simulate_payload_mass", value=2.0)])[0]
    assert not result.successful and "simulate_payload_mass" in result.reason  # restart only


def test_a_bad_simulated_payload_is_refused_at_start(context, config):  # noqa: F811
    from assembler_ros.nodes.leg_driver import LegDriverNode

    with pytest.raises(
        rclpy.exceptions.InvalidParameterValueException, match="simulate_payload_mass: must be"
    ):
        LegDriverNode(
            context=context, parameter_overrides=[Parameter("simulate_payload_mass", value=-1.0)]
        )


def set_ok(node, **values):
    results = node.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert all(r.successful for r in results), [r.reason for r in results]


def test_load_cell_faults_are_injected_when_set_and_removed(stack, config):  # noqa: F811
    s = stack()
    lengths = np.round(s.sim.positions(), 6)
    base = statics_at(config, lengths)
    set_ok(s.node, simulate_spike_force=10.0, simulate_spiked_legs="sp1_leg3, sp2_leg0")
    extra = np.zeros(24)
    extra[[9, 12]] = 10.0

    def read_extra():
        latest = np.array(s.joint_states[-1].effort) - base if s.joint_states else None
        return latest is not None and np.max(np.abs(latest - extra)) < NOISE_TOL

    s.wait_until(read_extra, 2.0, "the spiked load cells reading 10 N extra")
    np.testing.assert_allclose(s.sim.true_forces(), base, atol=FK_TOL)  # readings only

    push, point = [5.0, -3.0, -30.0], [0.01, 0.02, 0.0]
    set_ok(s.node, simulate_external_force=push, simulate_external_force_point=point)
    fk = chain_forward_kinematics(config.sps, lengths.reshape(config.num_sps, 6))
    plates = compose(np.array([r.T_bottom_top for r in fk]))
    E = np.zeros((config.num_sps, 6))
    E[-1] = gravity_wrench(1.0, apply(plates[-1], np.array(point)), np.array(push))
    expected = leg_forces(config, plates, E).ravel()
    np.testing.assert_allclose(s.sim.true_forces(), expected, atol=FK_TOL)
    set_ok(s.node, simulate_external_force_plate=2)  # moved: the end effector's is removed
    E2 = np.zeros_like(E)
    E2[1] = gravity_wrench(1.0, apply(plates[2], np.array(point)), np.array(push))
    np.testing.assert_allclose(
        s.sim.true_forces(), leg_forces(config, plates, E2).ravel(), atol=FK_TOL
    )
    set_ok(s.node, simulate_external_force=[0.0, 0.0, 0.0], simulate_spiked_legs="")
    np.testing.assert_allclose(s.sim.true_forces(), base, atol=FK_TOL)
    for name, value in (
        ("simulate_spiked_legs", "sp9_leg0"),
        ("simulate_spike_force", float("nan")),
        ("simulate_external_force", [0.0, 1.0]),
        ("simulate_external_force_plate", 0),
    ):
        result = s.node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason
