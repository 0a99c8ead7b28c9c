"""The driver tests' rig: the simulator, the control loop and a sniffer on one bus."""

import uuid

import can
import numpy as np

from assembler_ros.can import protocol as P
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.can.protocol import load_protocol
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import LegDriver
from assembler_ros.driver.safety import Level, Mode
from assembler_ros.sim.faulty_bus import FaultyBus
from assembler_ros.sim.process import SimProcess
from assembler_ros.sim.simulator import SimConfig, Simulator

PROTO = load_protocol()


class Rig:
    """Simulator + driver + a sniffer that records every frame on the bus. ``process``: the
    simulator in its own process on the ipc bus; else in this one, the driver on a FaultyBus.
    ``settings``: the simulator's (default: SimConfig with 0.1 N of noise)."""

    def __init__(self, assembler, wait_until, process=True, settings=None, **params):
        self.channel = f"drv-{uuid.uuid4().hex[:8]}"
        interface = "ipc" if process else "virtual"
        self.config = driver_config(
            {"interface": interface, "channel": self.channel, **params}, assembler
        )
        settings = settings or SimConfig(force_noise_std=0.1)
        self.sim = (
            SimProcess(self.channel, assembler, settings)
            if process
            else Simulator.open("virtual", self.channel, assembler, settings).start()
        )
        self.sniffer = can.Bus(interface=interface, channel=self.channel)
        self.bus = (
            can.Bus(interface="ipc", channel=self.channel) if process else FaultyBus(self.channel)
        )
        self.driver = LegDriver(self.config, self.bus, owns_bus=True).start()
        self.wait_until = wait_until

    def close(self):
        self.driver.close()
        self.sim.close()
        self.sniffer.shutdown()

    def snap(self):
        return self.driver.snapshot()

    def ready(self):
        # measurements in (the snapshot before the first cycle has no conditions at all), none in
        # error
        self.wait_until(
            lambda: (
                np.all(np.isfinite(self.snap().positions))
                and np.all(np.isfinite(self.snap().forces))
                and all(c.level is not Level.ERROR for c in self.snap().conditions)
            ),
            2.0,
            "healthy feedback",
        )

    def enable(self):
        self.ready()
        result = self.driver.enable(True)
        assert result.ok, result.message
        assert self.snap().mode is Mode.HOLD

    def move(self, goal, fraction=0.6, leg_motion=None):
        duration, points = leg_motion(
            self.snap().positions, goal, self.config.velocity_max, fraction
        )
        assert self.driver.submit(LEG_NAMES, points).ok
        result = self.driver.execute()
        assert result.ok, result.message
        return duration

    def sent_setpoints(self, times: bool = False):
        """(K, 24) m: every complete set of HostSetpoint frames seen on the bus since the last
        call; with ``times``, (K,) s bus timestamps of each set's last frame first."""
        groups, rows, stamps = {}, [], []
        while (msg := self.sniffer.recv(timeout=0)) is not None:
            frame = PROTO.decode(msg)
            if isinstance(frame, P.SetpointFrame):
                groups[frame.group] = frame.positions
                if frame.group == 7 and len(groups) == 8:
                    rows.append(np.concatenate([groups[g] for g in range(8)]))
                    stamps.append(msg.timestamp)
        return (np.array(stamps), np.array(rows)) if times else np.array(rows)
