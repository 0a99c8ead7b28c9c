"""Leg-driver settings: the ``leg_driver`` node's parameters plus the robot's leg limits.

Everything is SI (m, m/s, m/s^2, s, N). The node reads the parameters from
``config/leg_driver.yaml`` and the robot's leg limits (``length_min``, ``length_max``,
``velocity_max``, ``acceleration_max``, and ``force_max`` as the load-cell limit) from
``config/assembler.yaml``. Each parameter's entry (type, default, unit, rules, description)
is its DriverConfig field. Every value is checked on construction; an error names the
parameter and the reason, and a rate whose worst-case bus load exceeds ``max_bus_load`` is
refused with the arithmetic.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from assembler_ros.can.bus_load import BusLoad, bus_load
from assembler_ros.can.legs import NUM_SPS
from assembler_ros.can.protocol import Protocol, load_protocol
from assembler_ros.core.config import AssemblerConfig, ConfigError, load_config
from assembler_ros.core.parameters import Param, Rule, Table, integer, number

#: Fixed safety timings (msg_docs/leg_driver.md).
STALE_CYCLES = 3  # feedback / load-cell data older than this many cycles -> stop and hold
STATUS_STALE_PERIODS = 3  # actuator status older than this many status periods -> stop and hold
TIMEOUT_FACTOR = 1.1  # execution running past TIMEOUT_FACTOR * duration + TIMEOUT_MARGIN -> abort
TIMEOUT_MARGIN = 0.5  # s
# s: the validation's grid, checked in chunks, stays under 15 M samples
TRAJECTORY_DURATION_CAP = 3600.0
TRAJECTORY_POINTS_CAP = 10_000  # building the curve of this many points holds the GIL about 30 ms
# m: half the wire's 1 um step; a length that rounds onto a limit is at the limit
LIMIT_SLACK = 0.5e-6


@functools.lru_cache(maxsize=None)
def packaged_protocol() -> Protocol:
    """The packaged DBC, loaded once per process."""
    return load_protocol()


@functools.lru_cache(maxsize=None)
def _packaged_robot() -> AssemblerConfig:
    """The packaged config/assembler.yaml, loaded once per process."""
    return load_config()


def _parameter(
    type_: str,
    default: Any,
    unit: str,
    description: str,
    rules: Rule | tuple[Rule, ...] = (),
    read_only: bool = False,
) -> Any:
    """A field that is a leg_driver parameter: its table entry (the field's name, ``default``
    and the rest, see core.parameters.Param) rides in the field's metadata."""
    return dataclasses.field(
        default=default,
        metadata={
            "parameter": dict(
                type=type_, unit=unit, description=description, rules=rules, read_only=read_only
            )
        },
    )


def _robot(name: str) -> Any:
    """A field from the robot description's ``name`` (assembler.leg.*): driver_config passes
    it from the description the node loaded; a bare DriverConfig() has the packaged one's."""
    return dataclasses.field(
        default_factory=lambda: getattr(_packaged_robot(), name), metadata={"robot": name}
    )


_POSITIVE = number("expected a finite number > 0", above=0)
_NON_EMPTY = Rule("expected a non-empty string", lambda v: isinstance(v, str) and bool(v.strip()))


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """Validated driver settings. The fields made with ``_parameter`` are the leg_driver node's
    parameters of the same names (PARAMETERS); the others are the robot's limits, SI:
    ``length_min``, ``length_max`` (m), ``velocity_max`` (m/s, trajectories and the guard),
    ``acceleration_max`` (m/s^2, the stop ramp), ``force_limit`` (N, the load-cell limit,
    assembler.leg.force_max: above it, quick stop).
    """

    interface: str = _parameter(
        "string",
        "virtual",
        "-",
        "python-can interface (socketcan on the robot)",
        _NON_EMPTY,
        read_only=True,
    )
    channel: str = _parameter(
        "string",
        "assembler",
        "-",
        "python-can channel (can0 on the robot)",
        _NON_EMPTY,
        read_only=True,
    )
    bitrate: int = _parameter(
        "int",
        1_000_000,
        "bit/s",
        "the bus's bitrate, for the bus-load check (set on the interface itself)",
        integer("expected an integer in [10000, 1000000] bit/s (classic CAN)", 10_000, 1_000_000),
        read_only=True,
    )
    rate_hz: float = _parameter(
        "double",
        100.0,
        "Hz",
        "control-loop rate: every setpoint frame and heartbeat goes out once a cycle; "
        "refused when the worst-case bus load exceeds max_bus_load",
        (
            _POSITIVE,
            number(
                "at most 1000 Hz, the loop's sleep resolution",
                high=1000,
                form="{name}: {value} Hz is above 1000 Hz, the loop's sleep resolution",
            ),
        ),
    )
    max_bus_load: float = _parameter(
        "double",
        0.7,
        "-",
        "share of the bitrate the worst-case frame load may take",
        (_POSITIVE, number("a share of the bitrate in (0, 1]", high=1)),
    )
    start_tolerance: float = _parameter(
        "double", 0.001, "m", "a trajectory's first point vs the measured lengths", _POSITIVE
    )
    path_tolerance: float = _parameter(
        "double",
        0.005,
        "m",
        "measured vs commanded length while executing (beyond: abort)",
        _POSITIVE,
    )
    goal_tolerance: float = _parameter(
        "double", 0.0001, "m", "measured vs final length for success", _POSITIVE
    )
    command_timeout: float = _parameter(
        "double",
        1.0,
        "s",
        "for the actuators to confirm an enable",
        (_POSITIVE, number("at most 10 s", high=10)),
    )
    # Both bound the validation's work and memory before it starts.
    trajectory_duration_max: float = _parameter(
        "double",
        600.0,
        "s",
        "longest trajectory accepted",
        (
            _POSITIVE,
            number(f"at most {TRAJECTORY_DURATION_CAP:g} s", high=TRAJECTORY_DURATION_CAP),
        ),
    )
    trajectory_points_max: int = _parameter(
        "int",
        2_000,
        "-",
        "most points a trajectory may have",
        integer(f"expected an integer in [2, {TRAJECTORY_POINTS_CAP}]", 2, TRAJECTORY_POINTS_CAP),
    )
    # As ros2_control's controller manager; without the privilege the driver warns and
    # runs with normal scheduling.
    thread_priority: int = _parameter(
        "int",
        50,
        "-",
        "SCHED_FIFO priority of the control thread, 0 = normal scheduling",
        integer("expected an integer in [0, 99]", 0, 99),
        read_only=True,
    )
    length_min: float = _robot("length_min")
    length_max: float = _robot("length_max")
    velocity_max: float = _robot("velocity_max")
    acceleration_max: float = _robot("acceleration_max")
    force_limit: float = _robot("force_max")

    def __post_init__(self) -> None:
        PARAMETERS.check({n: getattr(self, n) for n in PARAMETERS.names})
        for name in ROBOT_FIELDS:
            if reason := _POSITIVE.reason(name, getattr(self, name)):
                raise ConfigError(reason)
        if not self.length_min < self.length_max:
            raise ConfigError(
                f"length_min {self.length_min} m must be below length_max {self.length_max} m"
            )
        protocol = packaged_protocol()
        lo, hi = protocol.length_range
        if self.length_min < lo or self.length_max > hi:
            raise ConfigError(
                f"leg limits [{self.length_min}, {self.length_max}] m exceed what the CAN "
                f"protocol carries, [{lo}, {hi}] m"
            )
        if self.force_limit >= protocol.force_full_scale:
            raise ConfigError(
                f"force_limit {self.force_limit} N must be below the load cells' full scale "
                f"{protocol.force_full_scale} N, or an overload could not be seen"
            )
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
        return (lengths < self.length_min - LIMIT_SLACK) | (
            lengths > self.length_max + LIMIT_SLACK
        )

    @property
    def bus_load(self) -> BusLoad:
        return bus_load(packaged_protocol(), self.rate_hz, self.bitrate, self.max_bus_load)

    def replace(self, **changes: Any) -> "DriverConfig":
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)


#: The leg_driver node's parameters that configure the driver (the node adds its own).
PARAMETERS = Table(
    *(
        Param(f.name, default=f.default, **f.metadata["parameter"])
        for f in dataclasses.fields(DriverConfig)
        if "parameter" in f.metadata
    )
)
#: DriverConfig field -> the robot description's (AssemblerConfig) field it comes from.
ROBOT_FIELDS = {
    f.name: f.metadata["robot"] for f in dataclasses.fields(DriverConfig) if "robot" in f.metadata
}


def driver_config(params: dict[str, Any], assembler: AssemblerConfig) -> DriverConfig:
    """Driver settings from node parameters (a subset of PARAMETERS; the rest default) and
    the robot description's limits."""
    unknown = sorted(set(params) - set(PARAMETERS.names))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown leg_driver parameter")
    if assembler.num_sps != NUM_SPS:
        raise ConfigError(
            f"assembler.num_sps: the leg bus carries {NUM_SPS} SPs, "
            f"the config has {assembler.num_sps}"
        )
    robot = {field: getattr(assembler, name) for field, name in ROBOT_FIELDS.items()}
    return DriverConfig(**robot, **params)
