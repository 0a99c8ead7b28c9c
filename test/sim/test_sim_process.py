"""The simulator in its own process behind a proxy (assembler_ros.sim.process), on the ipc bus."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from test_load_cell_faults import check_bad_injections_are_refused as check_refusals
from test_load_cell_faults import (
    check_sensor_faults_and_a_push_reach_the_wire as check_load_cell_faults,
)
from test_simulator import answer
from test_simulator import (
    test_a_stuck_leg_with_a_fault_reports_it_over_can as check_stuck_with_fault,
)
from test_simulator import (
    test_fault_injection_silence_spike_fault_error_frame as check_fault_injection,
)
from test_simulator import test_stuck_actuator_and_drop_rate as check_stuck_and_drops

from assembler_ros.can import protocol as P
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import GoalState, LegDriver
from assembler_ros.driver.safety import Mode
from assembler_ros.sim.process import SimProcess, SimProcessError
from assembler_ros.sim.simulator import SimConfig, rest_lengths

SETTLED_TOL = 1e-6  # m: the setpoint is whole micrometres (0.5 um rounding) plus float error


@pytest.fixture
def rig(config, channel):
    """(simulator process, host bus) on a fresh ipc channel; the simulator has no noise."""
    host = can.Bus(interface="ipc", channel=channel)
    sim = SimProcess(channel, config, SimConfig(force_noise_std=0.0, heartbeat_timeout=0.2))
    yield sim, host
    sim.close()
    host.shutdown()


def _alive(pid: int) -> bool:
    """The process exists and is no zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in "ZX"
    except OSError:
        return False


def test_the_proxy_observes_the_simulator(rig, config):
    sim, host = rig
    frames = answer(host, 1)
    feedback = sorted((f for f in frames if isinstance(f, P.FeedbackFrame)), key=lambda f: f.group)
    np.testing.assert_allclose(
        np.concatenate([f.positions for f in feedback]), rest_lengths(config), atol=0.5e-6
    )
    np.testing.assert_allclose(sim.positions(), rest_lengths(config), atol=1e-9)
    assert sim.stats().heartbeats == 1 and sim.true_forces().shape == (24,)
    sim.silence_feedback(range(3, 6))  # any iterable of legs
    assert sorted(f.group for f in answer(host, 2) if isinstance(f, P.FeedbackFrame)) == [
        0,
        2,
        3,
        4,
        5,
        6,
        7,
    ]
    with pytest.raises(ValueError, match=r"drop rate must lie in \[0, 1\]") as e:
        sim.set_drop_rate(1.5)  # the child's exception, raised here
    assert e.value.__notes__ == [f"(raised in simulator process {sim.pid})"]


def test_the_proxy_injects_faults_as_the_simulator_does(rig):
    check_fault_injection(rig)


def test_a_stuck_actuator_and_drops_through_the_proxy(rig, config):
    check_stuck_and_drops(rig, config)


def test_load_cell_faults_and_a_push_through_the_proxy(rig, config):
    check_load_cell_faults(rig, config)
    check_refusals(rig)


def test_a_stuck_leg_with_a_fault_and_the_sim_time_through_the_proxy(rig, config):
    check_stuck_with_fault(rig, config)
    assert 0.0 < rig[0].sim_time() < 60.0


def test_a_leg_driver_on_the_ipc_bus_enables_and_runs_a_trajectory(
    config, channel, wait_until, leg_motion
):
    driver_settings = driver_config({"interface": "ipc", "channel": channel}, config)
    driver = LegDriver(
        driver_settings, can.Bus(interface="ipc", channel=channel), owns_bus=True
    ).start()
    try:
        with SimProcess(channel, config, SimConfig(force_noise_std=0.1)) as sim:
            wait_until(
                lambda: np.all(np.isfinite(driver.snapshot().forces)),
                5.0,
                "feedback from the process",
            )
            result = driver.enable(True)
            assert result.ok, result.message
            goal = driver.snapshot().positions + 0.004 * np.where(np.arange(24) % 2, 1.0, -1.0)
            duration, points = leg_motion(
                driver.snapshot().positions, goal, driver_settings.velocity_max
            )
            assert driver.submit(LEG_NAMES, points).ok
            assert driver.execute().ok
            snap = wait_until(
                lambda: driver.snapshot().mode is Mode.HOLD and driver.snapshot(),
                duration + 3.0,
                "the goal",
            )
            assert snap.goals[-1].state is GoalState.SUCCEEDED, snap.goals[-1].text
            # HOLD comes on the driver's tolerance; the actuators settle on the last setpoint after
            # it
            wait_until(
                lambda: np.max(np.abs(sim.positions() - goal)) <= SETTLED_TOL,
                2.0,
                "the actuators settling",
            )
            np.testing.assert_allclose(snap.forces, sim.true_forces(), atol=6 * 0.1)
            assert driver.safe_stop().endswith("actuators disabled (they hold unpowered)")
    finally:
        driver.close()


def test_startup_errors_come_with_the_childs_message(config):
    with pytest.raises(ValueError, match="ipc bus: channel must be a name of 1..80 bytes") as e:
        SimProcess("", config)
    assert e.value.__notes__[0].startswith("(raised in simulator process")
    with pytest.raises(can.CanInterfaceNotImplementedError, match='Unknown interface type "nope"'):
        SimProcess("x", config, interface="nope")


def test_a_dead_child_is_a_clear_error_and_close_is_bounded(config, channel):
    sim = SimProcess(channel, config)
    os.kill(
        sim.pid, signal.SIGINT
    )  # a terminal's Ctrl-C: ignored, the parent's safe stop needs it
    assert sim.positions().shape == (24,)
    os.kill(sim.pid, signal.SIGKILL)
    t0 = time.monotonic()
    with pytest.raises(
        SimProcessError, match=rf"simulator process {sim.pid} is gone \(exit status -9\)"
    ):
        sim.positions()
    with pytest.raises(SimProcessError, match="ended with status -9"):
        sim.close()
    sim.close()  # once is enough
    assert time.monotonic() - t0 < 3.0 and not _alive(sim.pid)


def test_the_child_dies_with_its_parent(tmp_path, channel):
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import sys, time\n"
                "from assembler_ros.core.config import load_config\n"
                "from assembler_ros.sim.process import SimProcess\n"
                f"sim = SimProcess({channel!r}, load_config())\n"
                "print(sim.pid, flush=True)\n"
                "time.sleep(60)\n"
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        child = int(parent.stdout.readline())
        assert _alive(child)
        # SIGKILL: no finally, no atexit; the kernel closes its end of the control connection
        parent.kill()
        parent.wait(5.0)
        deadline = time.monotonic() + 5.0
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not _alive(child), "the simulator process outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        parent.stdout.close()
