"""The driver's modes and its safety monitor.

Modes (the state machine, run by ``control.LegDriver``; :data:`TRANSITIONS` is its table)::

    DISABLED --enable--> ENABLING --all 24 confirm ENABLED--> HOLD --execute--> EXECUTING
    ENABLING --not confirmed in time, a fault, stop--> DISABLED (latched)
    EXECUTING --goal reached--> HOLD
    EXECUTING --stop, or a HOLD fault--> STOPPING
    STOPPING --ramp at rest, or a refused step--> HOLD (latched)
    HOLD/STOPPING/QUICK_STOPPED --enable (re-arm)--> ENABLING
    any enabled mode --load-cell overload--> QUICK_STOPPED (latched)
    any mode --disable--> DISABLED

A stop or fault *latches* (in HOLD that is all it does): the driver holds and accepts no
trajectory until an explicit enable re-arms it (never automatically, whatever clears up).
:func:`monitor` evaluates every condition each cycle; a condition carries a diagnostic
level (diagnostic_msgs DiagnosticStatus levels) and the action it demands. With legs locked
(``driver.locks``) a locked actuator in FAULT is only reported, and a locked leg that leaves
its held length holds.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence

import numpy as np

from assembler_ros.can.legs import names_of
from assembler_ros.can.protocol import ActuatorState
from assembler_ros.driver.config import (
    STALE_CYCLES,
    STATUS_STALE_PERIODS,
    TIMEOUT_FACTOR,
    TIMEOUT_MARGIN,
    DriverConfig,
)
from assembler_ros.driver.locks import NO_LOCKS, Locks, moved
from assembler_ros.driver.measurements import Measurements


class Mode(str, enum.Enum):
    DISABLED = "disabled"  # actuators disabled, no setpoints streamed
    ENABLING = "enabling"  # ENABLE sent, holding the measured lengths until all 24 confirm
    HOLD = "hold"  # streaming a constant setpoint
    EXECUTING = "executing"  # streaming the interpolated trajectory
    STOPPING = "stopping"  # braking the setpoints to rest at acceleration_max
    QUICK_STOPPED = "quick_stopped"  # QUICK_STOP sent: the actuators brake and hold on their own


#: Modes in which the actuators are (meant to be) enabled and tracking setpoints.
TRACKING = (Mode.HOLD, Mode.EXECUTING, Mode.STOPPING)

#: mode -> the modes it may change to: the diagram above (staying in a mode is no change).
TRANSITIONS: dict[Mode, frozenset[Mode]] = {
    Mode.DISABLED: frozenset({Mode.ENABLING}),
    Mode.ENABLING: frozenset({Mode.HOLD, Mode.QUICK_STOPPED, Mode.DISABLED}),
    Mode.HOLD: frozenset({Mode.EXECUTING, Mode.ENABLING, Mode.QUICK_STOPPED, Mode.DISABLED}),
    Mode.EXECUTING: frozenset({Mode.HOLD, Mode.STOPPING, Mode.QUICK_STOPPED, Mode.DISABLED}),
    Mode.STOPPING: frozenset({Mode.HOLD, Mode.ENABLING, Mode.QUICK_STOPPED, Mode.DISABLED}),
    Mode.QUICK_STOPPED: frozenset({Mode.ENABLING, Mode.DISABLED}),
}


class Level(enum.IntEnum):
    OK = 0
    WARN = 1
    ERROR = 2


class Action(enum.Enum):
    NONE = "none"  # report only
    HOLD = "hold"  # abort any execution, brake to rest, hold, latch
    QUICK_STOP = "quick_stop"  # command a device quick stop, latch


@dataclasses.dataclass(frozen=True)
class Condition:
    level: Level
    action: Action
    text: str
    #: an enable is the remedy (actuators that left ENABLED on their own: heartbeat-loss quick
    #: stop, a device fault), so it does not block one
    cleared_by_enable: bool = False


@dataclasses.dataclass(frozen=True, eq=False)
class Execution:
    """An execution in progress: elapsed and planned duration s; setpoints (W, 24) m, the
    last W sets sent, oldest first (or (24,), the last alone).

    The measured lengths answer a heartbeat that went out after the last set, and under load
    up to STALE_CYCLES cycles late: a leg anywhere between its recent setpoints lags, it does
    not leave the path. Its path error is the distance to that range."""

    elapsed: float
    duration: float
    setpoints: np.ndarray


def _groups(mask: np.ndarray, key: np.ndarray) -> list[np.ndarray]:
    """The legs of ``mask`` split by equal ``key``: one report per frame's worth of legs."""
    groups = []
    legs = np.flatnonzero(mask)
    while legs.size:
        same = legs[key[legs] == key[legs[0]]]
        groups.append(same)
        legs = legs[~np.isin(legs, same)]
    return groups


def _stale(
    m: Measurements, now: float, stream: str, label: str, limit: float, asked: float = math.inf
) -> list[Condition]:
    """Legs whose ``stream`` is older than ``limit`` s and was last received before ``asked``
    (monotonic s): a device that has not answered what the host asked for since."""
    ages = m.ages(stream, now)
    shown = np.round(ages, 3)  # the legs of one frame share an age
    out = []
    for legs in _groups((ages > limit) & (m.received[stream] < asked), shown):
        age = shown[legs[0]]
        text = (
            f"no {label} received from {names_of(legs)}"
            if not np.isfinite(age)
            else f"{label} of {names_of(legs)} is {1e3 * age:.0f} ms old "
            f"(limit {1e3 * limit:.0f} ms)"
        )
        out.append(Condition(Level.ERROR, Action.HOLD, text))
    return out


def monitor(
    m: Measurements,
    now: float,
    config: DriverConfig,
    status_period: float,
    mode: Mode,
    bus_faults: Sequence[str],
    tx_failed_cycles: int,
    tx_error: str,
    execution: Execution | None,
    asked: float = math.inf,
    locks: Locks = NO_LOCKS,
) -> list[Condition]:
    """Every condition in force this cycle, most severe action first.

    Args:
        m: measurements; now: monotonic s.
        status_period: s, the ActuatorStatus period.
        mode: the driver's mode (decides which actuator states are expected).
        bus_faults: fatal error frames received since the last cycle.
        tx_failed_cycles: consecutive cycles with a failed send (STALE_CYCLES of them hold);
            tx_error: the last send error.
        execution: the execution in progress, if any.
        asked: monotonic s the oldest of the last STALE_CYCLES heartbeats was sent (inf: one
            every cycle). The devices sample on the heartbeat, so feedback and load-cell data
            are stale only when older than STALE_CYCLES cycles *and* that many heartbeats went
            unanswered: a host that stalled and asked nothing meanwhile is not told its
            devices went silent (the loop reports its own stall).
        locks: the locked legs (``driver.locks``): a locked actuator in FAULT is reported
            (WARN, no action) instead of stopping the driver; a locked leg measured farther
            than goal_tolerance from its held length is an ERROR that holds.
    """
    out: list[Condition] = []
    # the bus itself first: a dead bus also starves the feedback, and the cause should latch
    for text in bus_faults:
        out.append(Condition(Level.ERROR, Action.HOLD, f"CAN controller error: {text}"))
    if tx_failed_cycles >= STALE_CYCLES:
        out.append(
            Condition(
                Level.ERROR,
                Action.HOLD,
                f"CAN transmit failed in {tx_failed_cycles} consecutive cycles ({tx_error})",
            )
        )
    elif tx_failed_cycles:
        out.append(
            Condition(
                Level.WARN,
                Action.NONE,
                f"CAN transmit failed in the last {tx_failed_cycles} cycle(s) ({tx_error})",
            )
        )
    cycle = config.period
    out += _stale(m, now, "feedback", "feedback", STALE_CYCLES * cycle, asked)
    out += _stale(m, now, "load_cell", "load-cell data", STALE_CYCLES * cycle, asked)
    out += _stale(m, now, "status", "actuator status", STATUS_STALE_PERIODS * status_period)
    enabled = mode in TRACKING or mode is Mode.ENABLING
    over = np.abs(np.nan_to_num(m.forces)) > config.force_limit
    for k in np.flatnonzero(over):
        out.append(
            Condition(
                Level.ERROR,
                Action.QUICK_STOP if enabled else Action.NONE,
                f"load cell of {names_of([k])} reads {m.forces[k]:.1f} N, beyond the limit "
                f"+-{config.force_limit} N: quick stop",
            )
        )
    outside = config.outside_limits(m.positions)
    for k in np.flatnonzero(outside):
        out.append(
            Condition(
                Level.ERROR,
                Action.HOLD,
                f"measured length of {names_of([k])} {m.positions[k]:.6f} m is outside "
                f"[{config.length_min}, {config.length_max}] m",
            )
        )
    for leg, error in moved(locks, m.positions, config.goal_tolerance):
        held = locks.as_dict()[leg]
        out.append(
            Condition(
                Level.ERROR,
                Action.HOLD,
                f"locked leg {names_of([leg])} moved: measured {m.positions[leg]:.6f} m, "
                f"{1e3 * error:.3f} mm from its held length {held:.6f} m (goal_tolerance "
                f"{1e3 * config.goal_tolerance:g} mm); lock it again where it stands to go on",
            )
        )
    locked = locks.mask
    if mode in TRACKING:
        wrong = (m.states != ActuatorState.ENABLED) & np.isfinite(m.received["status"])
        tolerated = wrong & locked & (m.states == ActuatorState.FAULT)
        wrong &= ~tolerated
        out += [
            Condition(
                Level.WARN,
                Action.NONE,
                f"locked actuators {names_of(legs)} are {m.describe_leg_state(legs[0])}: "
                f"tolerated, held at their locked lengths",
            )
            for legs in _groups(tolerated, m.faults)
        ]
        out += [
            Condition(
                Level.ERROR,
                Action.HOLD,
                f"actuators {names_of(legs)} are {m.describe_leg_state(legs[0])}, "
                f"expected enabled",
                cleared_by_enable=True,
            )
            for legs in _groups(wrong, m.states * 64 + m.faults)
        ]
    else:
        faulted = m.states == ActuatorState.FAULT
        out += [
            Condition(
                Level.WARN,
                Action.NONE,
                f"actuators {names_of(legs)} report {m.describe_leg_state(legs[0])}",
            )
            for legs in _groups(faulted, m.faults)
        ]
    if execution is not None:
        out += _execution(m, execution, config)
    rank = {Action.QUICK_STOP: 0, Action.HOLD: 1, Action.NONE: 2}
    return sorted(out, key=lambda c: rank[c.action])


def _execution(m: Measurements, e: Execution, config: DriverConfig) -> list[Condition]:
    out = []
    recent = np.atleast_2d(e.setpoints)
    error = np.maximum(
        np.maximum(np.min(recent, axis=0) - m.positions, m.positions - np.max(recent, axis=0)), 0.0
    )
    k = int(np.nanargmax(error)) if np.any(np.isfinite(error)) else 0
    if error[k] > config.path_tolerance:
        out.append(
            Condition(
                Level.ERROR,
                Action.HOLD,
                f"path tolerance: {names_of([k])} is {1e3 * error[k]:.2f} mm from its setpoint "
                f"(path_tolerance {1e3 * config.path_tolerance:g} mm): aborted",
            )
        )
    limit = TIMEOUT_FACTOR * e.duration + TIMEOUT_MARGIN
    if e.elapsed > limit:
        out.append(
            Condition(
                Level.ERROR,
                Action.HOLD,
                f"execution timeout: still short of the goal {e.elapsed:.2f} s into a "
                f"{e.duration:.2f} s trajectory (limit {TIMEOUT_FACTOR:g} x duration + "
                f"{TIMEOUT_MARGIN:g} s = {limit:.2f} s): aborted",
            )
        )
    return out
