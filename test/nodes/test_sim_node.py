"""The simulator as a ROS 2 node: settings and fault injection by parameter
(assembler_ros.nodes.sim)."""

import re
import signal
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest
import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter

from assembler_ros.nodes.sim import PARAMETERS, SimNode

pytestmark = [pytest.mark.ros, pytest.mark.usefixtures("leak_check")]


@pytest.fixture
def sim_node():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes = []

    def make(**params):
        overrides = [Parameter("channel", value=f"simnode-{uuid.uuid4().hex[:8]}")]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        nodes.append(SimNode(context=ctx, parameter_overrides=overrides))
        return nodes[-1]

    yield make
    for n in nodes:
        n.shutdown()
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def test_settings_and_faults_from_parameters(sim_node):
    node = sim_node(
        stuck_legs=[2, 3], force_offsets=[1.5] * 24, force_noise_std=0.0, drop_rate=0.25
    )
    sim = node.sim
    assert np.flatnonzero(sim._bank.stuck).tolist() == [2, 3] and sim._drop_rate == 0.25
    assert np.all(sim._cells.offsets == 1.5) and sim._cells.noise_std == 0.0
    results = node.set_parameters(
        [
            Parameter("stuck_legs", value=[5]),
            Parameter("silenced_feedback", value=[0, 23]),
            Parameter("silenced_load_cells", value=[7]),
            Parameter("spiked_legs", value=[1]),
            Parameter("spike_force", value=120.0),
            Parameter("drop_rate", value=0.0),
        ]
    )
    assert all(r.successful for r in results)
    assert np.flatnonzero(sim._bank.stuck).tolist() == [5]
    assert np.flatnonzero(sim._silent_feedback).tolist() == [0, 23]
    assert np.flatnonzero(sim._silent_cells).tolist() == [7]
    assert np.flatnonzero(sim._cells.spikes).tolist() == [1] and sim._cells.spikes[1] == 120.0
    assert node.set_parameters([Parameter("silenced_feedback", Parameter.Type.INTEGER_ARRAY, [])])[
        0
    ].successful
    assert not np.any(sim._silent_feedback)


def test_a_stuck_leg_with_a_fault_on_command_and_at_a_sim_time(sim_node, wait_until):
    from assembler_ros.can.protocol import ActuatorState, Command, Fault

    node = sim_node(stick_at_legs=[9], stick_at_time=0.3, stick_at_fault="overcurrent")
    sim = node.sim
    (entry,) = sim.config.stuck_schedule
    assert (entry.leg, entry.at, entry.fault) == (9, 0.3, Fault.OVERCURRENT)
    with sim._lock:
        sim._bank.command(Command.ENABLE)  # as the driver's enable would
    wait_until(lambda: sim.stuck()[0][9], 2.0, "the scheduled jam")
    assert sim.states()[0][9] == ActuatorState.FAULT and sim.sim_time() >= 0.3
    # on command: stuck_legs with stuck_fault
    result = node.set_parameters(
        [Parameter("stuck_legs", value=[4]), Parameter("stuck_fault", value="internal")]
    )
    assert all(r.successful for r in result)
    stuck, faults = sim.stuck()
    assert np.flatnonzero(stuck).tolist() == [4, 9]  # the scheduled jam stays
    assert faults[4] == Fault.INTERNAL and sim.states()[1][4] == Fault.INTERNAL
    assert node.set_parameters([Parameter("stuck_fault", value="")])[0].successful
    assert sim.stuck()[1][4] == Fault.NONE  # still stuck, no longer reporting a new fault
    assert node.set_parameters([Parameter("stuck_legs", Parameter.Type.INTEGER_ARRAY, [])])[
        0
    ].successful
    assert np.flatnonzero(sim.stuck()[0]).tolist() == [9]


@pytest.mark.parametrize(
    "name, value, reason",
    [
        ("stuck_legs", [24], r"stuck_legs: leg indices lie in 0..23, got \[24\]"),
        ("stuck_fault", "jam", r"stuck_fault: unknown fault 'jam', expected one of '', 'none'"),
        ("stick_at_time", 5.0, "stick_at_time: fixed at start"),
        ("stick_at_legs", [3], "stick_at_legs: fixed at start"),
        ("drop_rate", 1.5, r"drop_rate must lie in \[0, 1\]"),
        ("velocity_max", 0.1, "velocity_max: fixed at start"),
        ("force_offsets", [1.0] * 24, "force_offsets: fixed at start"),  # read once, at start
        ("initial_lengths", [0.48] * 24, "initial_lengths: fixed at start"),
    ],
)
def test_bad_parameters_are_refused_with_a_reason(sim_node, name, value, reason):
    result = sim_node().set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert re.search(reason, result.reason)


def test_the_script_runs_and_stops_on_sigint():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "assembler_ros.nodes.sim",
            "--ros-args",
            "-p",
            f"channel:=simproc-{uuid.uuid4().hex[:8]}",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 15
        line = ""
        while "simulating 24 actuators" not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        assert "simulating 24 actuators and load cells on virtual:simproc-" in line
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0


@pytest.mark.parametrize(
    "params, reason",
    [
        (dict(stick_at_legs=[30]), "stick_at_legs: leg indices lie in 0..23"),
        (dict(stick_at_time=-1.0), "stick_at_time must be a finite number >= 0"),
        (dict(stick_at_fault="stuck"), "stick_at_fault: unknown fault 'stuck'"),
    ],
)
def test_a_bad_scheduled_jam_at_start_is_a_clear_error(sim_node, params, reason):
    with pytest.raises(InvalidParameterValueException, match=re.escape(reason)):
        sim_node(**params)


def test_a_wrong_length_leg_list_at_start_is_a_clear_error(sim_node):
    with pytest.raises(
        InvalidParameterValueException, match="force_offsets: expected 24 values or none"
    ):
        sim_node(force_offsets=[1.0, 2.0])


def test_the_table_is_declared_and_described(sim_node):
    node = sim_node()
    rclpy_own = {"use_sim_time", "start_type_description_service"}
    assert set(node.list_parameters([], 0).names) - rclpy_own == set(PARAMETERS.names)
    drop, speed, stuck = node.describe_parameters(["drop_rate", "velocity_max", "stuck_legs"])
    assert (drop.floating_point_range[0].from_value, drop.floating_point_range[0].to_value) == (
        0.0,
        1.0,
    )
    assert not drop.read_only and speed.read_only and speed.description.endswith("[m/s]")
    assert (
        stuck.type == Parameter.Type.INTEGER_ARRAY.value
        and stuck.additional_constraints == "leg indices lie in 0..23"
    )
