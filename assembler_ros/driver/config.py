"""Leg-driver settings: the ``leg_driver`` node's parameters plus the robot's leg limits.

Everything is SI (m, m/s, m/s^2, s, N). The node reads the parameters from
``config/leg_driver.yaml`` and the robot's leg limits (``length_min``, ``length_max``,
``velocity_max``, ``acceleration_max``, and ``force_max`` as the load-cell limit) from
``config/assembler.yaml``. Every value is
checked on construction; an error names the parameter and the reason, and a rate whose
worst-case bus load exceeds ``max_bus_load`` is refused with the arithmetic.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np

from assembler_ros.can.bus_load import BusLoad, bus_load
from assembler_ros.can.legs import NUM_SPS
from assembler_ros.can.protocol import Protocol, load_protocol
from assembler_ros.core.config import AssemblerConfig, ConfigError

#: Fixed safety timings (msg_docs/leg_driver.md).
STALE_CYCLES = 3  # feedback / load-cell data older than this many cycles -> stop and hold
STATUS_STALE_PERIODS = 3  # actuator status older than this many status periods -> stop and hold
TIMEOUT_FACTOR = 1.1  # execution running past TIMEOUT_FACTOR * duration + TIMEOUT_MARGIN -> abort
TIMEOUT_MARGIN = 0.5  # s
TRAJECTORY_DURATION_CAP = 3600.0  # s: the validation's grid, checked in chunks, stays under 15 M samples
TRAJECTORY_POINTS_CAP = 10_000  # building the curve of this many points holds the GIL about 30 ms
LIMIT_SLACK = 0.5e-6  # m: half the wire's 1 um step; a length that rounds onto a limit is at the limit


@functools.lru_cache(maxsize=None)
def packaged_protocol() -> Protocol:
    """The packaged DBC, loaded once per process."""
    return load_protocol()


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """Validated driver settings; the field names are the node's parameter names.

    Attributes:
        interface, channel: python-can bus (``socketcan``/``can0`` on the robot).
        bitrate: bit/s of the bus, for the bus-load check (set on the interface itself).
        rate_hz: control-loop rate; every setpoint frame and heartbeat goes out once a cycle.
        max_bus_load: share of the bitrate the worst-case frame load may take.
        start_tolerance: m, a trajectory's first point vs the measured lengths.
        path_tolerance: m, measured vs commanded length while executing (beyond: abort).
        goal_tolerance: m, measured vs final length for success.
        command_timeout: s, for the actuators to confirm an enable.
        trajectory_duration_max: s, longest trajectory accepted; trajectory_points_max: most
            points accepted. Both bound the validation's work and memory before it starts.
        thread_priority: SCHED_FIFO priority of the control thread (1..99; 0 = normal
            scheduling), as ros2_control's controller manager; without the privilege the
            driver warns and runs with normal scheduling.
        length_min, length_max: m, leg limits (assembler.leg.*).
        velocity_max, acceleration_max: actuator limits, m/s and m/s^2 (assembler.leg.*):
            trajectories and the guard; the stop ramp.
        force_limit: N, load-cell limit (assembler.leg.force_max): above it, quick stop.
    """

    interface: str = "virtual"
    channel: str = "assembler"
    bitrate: int = 1_000_000
    rate_hz: float = 100.0
    max_bus_load: float = 0.7
    start_tolerance: float = 0.001
    path_tolerance: float = 0.005
    goal_tolerance: float = 0.0001
    command_timeout: float = 1.0
    trajectory_duration_max: float = 600.0
    trajectory_points_max: int = 2_000
    thread_priority: int = 50
    length_min: float = 0.38044
    length_max: float = 0.580434
    velocity_max: float = 0.025
    acceleration_max: float = 0.1
    force_limit: float = 889.644

    def __post_init__(self) -> None:
        for name in ("interface", "channel"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v.strip():
                raise ConfigError(f"{name}: expected a non-empty string, got {v!r}")
        if isinstance(self.bitrate, bool) or not isinstance(self.bitrate, int) or not 10_000 <= self.bitrate <= 1_000_000:
            raise ConfigError(f"bitrate: expected an integer in [10000, 1000000] bit/s (classic CAN), got {self.bitrate!r}")
        if isinstance(self.thread_priority, bool) or not isinstance(self.thread_priority, int) \
                or not 0 <= self.thread_priority <= 99:
            raise ConfigError(f"thread_priority: expected an integer in [0, 99], got {self.thread_priority!r}")
        if isinstance(self.trajectory_points_max, bool) or not isinstance(self.trajectory_points_max, int) \
                or not 2 <= self.trajectory_points_max <= TRAJECTORY_POINTS_CAP:
            raise ConfigError(f"trajectory_points_max: expected an integer in [2, {TRAJECTORY_POINTS_CAP}], "
                              f"got {self.trajectory_points_max!r}")
        for name in ("rate_hz", "max_bus_load", "velocity_max", "acceleration_max", "start_tolerance",
                     "path_tolerance", "goal_tolerance", "command_timeout", "trajectory_duration_max",
                     "length_min", "length_max", "force_limit"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name}: expected a finite number > 0, got {v!r}")
        if self.rate_hz > 1000:
            raise ConfigError(f"rate_hz: {self.rate_hz} Hz is above 1000 Hz, the loop's sleep resolution")
        if self.max_bus_load > 1:
            raise ConfigError(f"max_bus_load: a share of the bitrate in (0, 1], got {self.max_bus_load}")
        if not self.length_min < self.length_max:
            raise ConfigError(f"length_min {self.length_min} m must be below length_max {self.length_max} m")
        protocol = packaged_protocol()
        lo, hi = protocol.length_range
        if self.length_min < lo or self.length_max > hi:
            raise ConfigError(f"leg limits [{self.length_min}, {self.length_max}] m exceed what the CAN "
                              f"protocol carries, [{lo}, {hi}] m")
        if self.force_limit >= protocol.force_full_scale:
            raise ConfigError(f"force_limit {self.force_limit} N must be below the load cells' full scale "
                              f"{protocol.force_full_scale} N, or an overload could not be seen")
        if self.command_timeout > 10:
            raise ConfigError(f"command_timeout: at most 10 s, got {self.command_timeout}")
        if self.trajectory_duration_max > TRAJECTORY_DURATION_CAP:
            raise ConfigError(f"trajectory_duration_max: at most {TRAJECTORY_DURATION_CAP:g} s, "
                              f"got {self.trajectory_duration_max}")
        load = self.bus_load
        if not load.ok:
            raise ConfigError(f"rate_hz: {self.rate_hz} Hz refused: {load.describe()}")

    @property
    def period(self) -> float:
        """s, one control cycle."""
        return 1.0 / self.rate_hz

    @property
    def step_interval_max(self) -> float:
        """s, the longest interval one setpoint step may span (STALE_CYCLES periods). After a
        longer gap the actuators have been holding their last setpoint (or quick-stopped), so
        a step sized by the whole gap would be a jump, not the continuation of a motion."""
        return STALE_CYCLES * self.period

    def outside_limits(self, lengths: np.ndarray) -> np.ndarray:
        """Mask of ``lengths`` (..., 24) m beyond [length_min, length_max] by more than
        LIMIT_SLACK: a length the wire rounds onto a limit (a pose planned on it) is at it."""
        return (lengths < self.length_min - LIMIT_SLACK) | (lengths > self.length_max + LIMIT_SLACK)

    @property
    def bus_load(self) -> BusLoad:
        return bus_load(packaged_protocol(), self.rate_hz, self.bitrate, self.max_bus_load)

    def replace(self, **changes: Any) -> "DriverConfig":
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)


#: Fields taken from the robot description (assembler.leg.*), not node parameters.
ROBOT_FIELDS = {"length_min": "length_min", "length_max": "length_max", "velocity_max": "velocity_max",
                "acceleration_max": "acceleration_max", "force_limit": "force_max"}
#: The node's parameters: every other field.
PARAMETERS = tuple(f.name for f in dataclasses.fields(DriverConfig) if f.name not in ROBOT_FIELDS)


def driver_config(params: dict[str, Any], assembler: AssemblerConfig) -> DriverConfig:
    """Driver settings from node parameters (a subset of PARAMETERS; the rest default)."""
    unknown = sorted(set(params) - set(PARAMETERS))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown leg_driver parameter")
    if assembler.num_sps != NUM_SPS:
        raise ConfigError(f"assembler.num_sps: the leg bus carries {NUM_SPS} SPs, the config has {assembler.num_sps}")
    robot = {field: getattr(assembler, name) for field, name in ROBOT_FIELDS.items()}
    return DriverConfig(**robot, **params)
