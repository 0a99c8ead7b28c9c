"""The driver and the simulator over SocketCAN (vcan0), where the kernel has AF_CAN.

Skips with the reason where it has not (this project's CI machine): creating the raw CAN
socket is the test, not the presence of ``socket.AF_CAN`` in Python. Inside the private
network namespace scripts/test.sh makes, vcan0 is created when root may do so.
"""

import os
import socket
import subprocess
from pathlib import Path

import can
import numpy as np
import pytest

from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import GoalState, LegDriver
from assembler_ros.driver.safety import Level, Mode
from assembler_ros.sim.simulator import Simulator

CHANNEL = "vcan0"


def af_can_problem() -> str | None:
    """Why raw CAN sockets cannot be used here, or None."""
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (AttributeError, OSError) as e:
        return f"kernel lacks AF_CAN: socket(AF_CAN, SOCK_RAW, CAN_RAW) failed ({e})"
    sock.close()
    return None


@pytest.fixture
def vcan():
    problem = af_can_problem()
    if problem:
        pytest.skip(problem)
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        if os.environ.get("ASSEMBLER_NETNS") != "1" or os.geteuid() != 0:
            pytest.skip(
                f"no {CHANNEL} interface (create it: ip link add dev {CHANNEL} type vcan; "
                f"ip link set up {CHANNEL})"
            )
        made = subprocess.run(
            ["ip", "link", "add", "dev", CHANNEL, "type", "vcan"], capture_output=True, text=True
        )
        if made.returncode != 0:
            pytest.skip(
                f"no {CHANNEL} in this network namespace and "
                f"'ip link add dev {CHANNEL} type vcan' failed: {made.stderr.strip()} "
                "(is the vcan module loaded?)"
            )
        subprocess.run(["ip", "link", "set", "up", CHANNEL], check=True)
    return CHANNEL


def test_trajectory_over_vcan(vcan, config, wait_until, leg_motion):
    sim = Simulator.open("socketcan", vcan, config).start()
    cfg = driver_config({"interface": "socketcan", "channel": vcan, "rate_hz": 100.0}, config)
    driver = LegDriver(cfg, can.Bus(interface="socketcan", channel=vcan), owns_bus=True).start()
    try:
        wait_until(
            lambda: all(c.level is not Level.ERROR for c in driver.snapshot().conditions),
            2.0,
            "feedback",
        )
        assert driver.enable(True).ok
        start = driver.snapshot().positions
        goal = start + 0.004 * np.where(np.arange(24) % 2, 1, -1)
        duration, points = leg_motion(start, goal, cfg.velocity_max)
        assert driver.submit(LEG_NAMES, points).ok and driver.execute().ok
        snap = wait_until(
            lambda: driver.snapshot().mode is Mode.HOLD and driver.snapshot(), duration + 2, "goal"
        )
        assert (
            snap.goals[-1].state is GoalState.SUCCEEDED
            and np.max(np.abs(snap.positions - goal)) < 1e-4
        )
        assert driver.safe_stop().endswith("actuators disabled (they hold unpowered)")
    finally:
        driver.close()
        sim.close()
