"""The simulator node's load-cell faults, external force and carried payload by parameter
(assembler_ros.nodes.sim)."""

import re

import numpy as np
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter
from test_sim_node import sim_node  # noqa: F401 - the fixture

pytestmark = [pytest.mark.ros, pytest.mark.usefixtures("leak_check")]


def test_the_payload_is_the_descriptions_unless_set(sim_node, config):  # noqa: F811
    cells = sim_node().sim._cells
    assert cells.config.payload_mass == config.payload_mass
    assert np.array_equal(cells.config.payload_point, config.payload_point)
    cells = sim_node(payload_mass=8.0, payload_point=[0.0, 0.02, 0.1]).sim._cells
    assert cells.config.payload_mass == 8.0
    assert cells.config.payload_point.tolist() == [0.0, 0.02, 0.1]


def test_load_cell_faults_and_a_push_from_parameters(sim_node):  # noqa: F811
    node = sim_node(frozen_load_cells=[1], drifting_load_cells=[4], drift_rate=2.0)
    cells = node.sim._cells
    assert np.flatnonzero(cells._frozen).tolist() == [1]
    assert np.flatnonzero(cells._drift_rate).tolist() == [4] and cells._drift_rate[4] == 2.0
    since = cells._drift_since[4]
    results = node.set_parameters(
        [
            Parameter("frozen_load_cells", value=[2, 3]),
            Parameter("dead_load_cells", value=[7]),
            Parameter("drifting_load_cells", value=[4, 5]),
            Parameter("external_force_plate", value=4),
            Parameter("external_force", value=[0.0, 0.0, -30.0]),
            Parameter("external_force_point", value=[0.1, 0.0, 0.0]),
        ]
    )
    assert all(r.successful for r in results), [r.reason for r in results]
    assert np.flatnonzero(cells._frozen).tolist() == [2, 3]
    assert np.flatnonzero(cells._dead).tolist() == [7]
    assert np.flatnonzero(cells._drift_rate).tolist() == [4, 5]
    assert cells._drift_since[4] == since  # drifting on at the same rate: not restarted
    assert cells._external_force[3].tolist() == [0.0, 0.0, -30.0]
    assert cells._external_point[3].tolist() == [0.1, 0.0, 0.0]
    # another plate: the first one is no longer pushed; plate 0 removes the force
    assert node.set_parameters([Parameter("external_force_plate", value=2)])[0].successful
    assert cells._external_force[3].tolist() == [0.0] * 3
    assert cells._external_force[1].tolist() == [0.0, 0.0, -30.0]
    assert node.set_parameters([Parameter("external_force_plate", value=0)])[0].successful
    assert not np.any(cells._external_force)
    assert node.set_parameters([Parameter("drift_rate", value=0.0)])[0].successful
    assert not np.any(cells._drift_rate)


@pytest.mark.parametrize(
    "name, value, reason",
    [
        ("frozen_load_cells", [24], "frozen_load_cells: leg indices lie in 0..23, got [24]"),
        ("dead_load_cells", [-1], "dead_load_cells: leg indices lie in 0..23"),
        ("drift_rate", float("nan"), "drift_rate must be a finite number, got nan"),
        ("spike_force", float("inf"), "spike_force must be a finite number, got inf"),
        ("external_force_plate", 5, "external_force_plate: 0 (none) or a plate 1..4, got 5"),
        ("external_force", [1.0, 2.0], "external_force: expected 3 finite numbers"),
        ("external_force_point", [0.0, float("nan"), 0.0], "external_force_point: expected 3"),
        ("payload_mass", 8.0, "payload_mass: fixed at start"),
        ("payload_point", [0.0, 0.0, 0.1], "payload_point: fixed at start"),
    ],
)
def test_bad_load_cell_parameters_are_refused_with_a_reason(sim_node, name, value, reason):  # noqa: F811
    node = sim_node()
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and reason in result.reason, result.reason
    cells = node.sim._cells
    assert not (cells._frozen.any() or cells._dead.any() or cells._drift_rate.any())
    assert not cells._external_force.any()


def test_a_bad_payload_at_start_is_a_clear_error(sim_node):  # noqa: F811
    with pytest.raises(
        InvalidParameterValueException,
        match=re.escape("payload_mass: must be a finite number >= 0 (kg)"),
    ):
        sim_node(payload_mass=-2.0)
