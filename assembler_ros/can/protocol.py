"""The leg-bus CAN protocol: ``config/assembler_can.dbc`` through cantools, strictly.

Classic CAN, 11-bit ids (msg_docs/can_protocol.md has every frame and its period). The
wire carries integers in micrometres (``*_um``) and millinewtons (``*_mN``); this module
is the only place they exist. Above it everything is SI: leg lengths in m, forces in N
(compression positive), times in s. Arrays are (24,) in flat leg order (``can.legs``).

Encoding is strict (cantools ``strict=True``): a value outside a signal's range is a
:class:`ProtocolError` naming the leg, never a wrap. Decoding raises only
:class:`ProtocolError` (wrong id, length, flags, an undefined enum value), whatever the
bytes; error frames decode to :class:`ErrorFrame`.
"""

from __future__ import annotations

import dataclasses
import enum
import os
from pathlib import Path
from typing import cast

import can
import cantools
import numpy as np

from assembler_ros.can.legs import NUM_LEGS, leg_name
from assembler_ros.core.checks import first_nonfinite
from assembler_ros.core.config import default_config_path

GROUP_LEGS = 3  # legs per setpoint / feedback / load-cell frame
STATUS_LEGS = 8  # legs per status frame
GROUPS = NUM_LEGS // GROUP_LEGS
STATUS_GROUPS = NUM_LEGS // STATUS_LEGS


class ProtocolError(ValueError):
    """A frame or value that the protocol cannot carry, or a DBC that does not match it."""


class Command(enum.IntEnum):
    """HostCommand.Command: applies to every actuator."""

    DISABLE = 0
    ENABLE = 1  # also resets a latched actuator fault
    QUICK_STOP = 2  # decelerate at the actuator's own limit, then hold; setpoints ignored


class ActuatorState(enum.IntEnum):
    DISABLED = 0  # unpowered; the self-locking actuator holds its length
    ENABLED = 1  # tracking the setpoints
    QUICK_STOP = 2  # braking or holding after a quick stop; needs ENABLE
    FAULT = 3  # holding with a fault code; needs ENABLE


class Fault(enum.IntEnum):
    NONE = 0
    HEARTBEAT_TIMEOUT = 1  # no HostHeartbeat for the actuator's timeout: quick stop
    SETPOINT_RANGE = 2  # a setpoint outside the actuator's stroke was refused
    OVERCURRENT = 3
    OVERTEMPERATURE = 4
    INTERNAL = 5


# --- SI <-> raw -------------------------------------------------------------------

UM_PER_M = 1e6
MN_PER_N = 1e3


def _to_raw(values: np.ndarray, per_si: float, what: str) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    bad = first_nonfinite(values)
    if bad is not None:
        raise ProtocolError(f"{what} of {leg_name(bad[0])} is not finite ({values[bad]})")
    return np.rint(values * per_si).astype(np.int64)


def meters_to_um(lengths: np.ndarray) -> np.ndarray:
    """(24,) m -> (24,) int um, rounded to the nearest micrometre. NaN/inf: ProtocolError."""
    return _to_raw(lengths, UM_PER_M, "length")


def um_to_meters(raw: np.ndarray) -> np.ndarray:
    return np.asarray(raw, dtype=float) / UM_PER_M


def newtons_to_mN(forces: np.ndarray) -> np.ndarray:
    """(24,) N -> (24,) int mN, rounded. NaN/inf: ProtocolError."""
    return _to_raw(forces, MN_PER_N, "force")


def mN_to_newtons(raw: np.ndarray) -> np.ndarray:
    return np.asarray(raw, dtype=float) / MN_PER_N


# --- decoded frames ----------------------------------------------------------------
# ``timestamp`` is the bus's receive time of the frame (s, the epoch clock python-can uses).


@dataclasses.dataclass(frozen=True)
class CommandFrame:
    command: Command
    timestamp: float


@dataclasses.dataclass(frozen=True)
class HeartbeatFrame:
    counter: int
    timestamp: float


@dataclasses.dataclass(frozen=True, eq=False)
class SetpointFrame:
    """Setpoints of legs ``3 * group`` .. ``3 * group + 2``; positions (3,) m."""

    group: int
    positions: np.ndarray
    timestamp: float


@dataclasses.dataclass(frozen=True, eq=False)
class FeedbackFrame:
    """Measured lengths of legs ``3 * group`` ..; positions (3,) m."""

    group: int
    positions: np.ndarray
    timestamp: float


@dataclasses.dataclass(frozen=True, eq=False)
class LoadCellFrame:
    """Load-cell forces of legs ``3 * group`` ..; forces (3,) N, compression positive."""

    group: int
    forces: np.ndarray
    timestamp: float


@dataclasses.dataclass(frozen=True)
class StatusFrame:
    """States and fault codes of legs ``8 * group`` .. ``8 * group + 7``."""

    group: int
    states: tuple[ActuatorState, ...]
    faults: tuple[Fault, ...]
    timestamp: float


# linux/can/error.h: error class in the id, controller details in data[1].
ERR_TX_TIMEOUT = 0x001
ERR_LOSTARB = 0x002
ERR_CRTL = 0x004
ERR_PROT = 0x008
ERR_TRX = 0x010
ERR_ACK = 0x020
ERR_BUSOFF = 0x040
ERR_BUSERROR = 0x080
ERR_RESTARTED = 0x100
ERR_CNT = 0x200
CRTL_RX_OVERFLOW = 0x01
CRTL_TX_OVERFLOW = 0x02
CRTL_RX_WARNING = 0x04
CRTL_TX_WARNING = 0x08
CRTL_RX_PASSIVE = 0x10
CRTL_TX_PASSIVE = 0x20
CRTL_ACTIVE = 0x40

_CLASS_NAMES = (
    (ERR_TX_TIMEOUT, "tx timeout"),
    (ERR_LOSTARB, "lost arbitration"),
    (ERR_CRTL, "controller"),
    (ERR_PROT, "protocol violation"),
    (ERR_TRX, "transceiver"),
    (ERR_ACK, "no ack"),
    (ERR_BUSOFF, "bus-off"),
    (ERR_BUSERROR, "bus error"),
    (ERR_RESTARTED, "controller restarted"),
    (ERR_CNT, "error counters"),
)
_CRTL_NAMES = (
    (CRTL_RX_OVERFLOW, "rx overflow"),
    (CRTL_TX_OVERFLOW, "tx overflow"),
    (CRTL_RX_WARNING, "rx warning"),
    (CRTL_TX_WARNING, "tx warning"),
    (CRTL_RX_PASSIVE, "rx error-passive"),
    (CRTL_TX_PASSIVE, "tx error-passive"),
    (CRTL_ACTIVE, "back to error-active"),
)
#: Controller conditions that lose frames or isolate the node: the driver stops on them.
_FATAL_CRTL = CRTL_RX_OVERFLOW | CRTL_TX_OVERFLOW | CRTL_RX_PASSIVE | CRTL_TX_PASSIVE
_FATAL_CLASSES = ERR_BUSOFF | ERR_TX_TIMEOUT
ERR_MASK = 0x3FF


@dataclasses.dataclass(frozen=True)
class ErrorFrame:
    """A controller error frame (SocketCAN's CAN_ERR_FLAG frames).

    ``fatal``: bus-off, tx timeout, a controller rx/tx overflow or error-passive state,
    which lose frames or cut the host off; the rest (warnings, lost arbitration, protocol
    and ack errors, restarts) are reported but do not stop the legs.
    """

    error_class: int
    controller: int
    fatal: bool
    description: str
    timestamp: float


def decode_error_frame(msg: can.Message) -> ErrorFrame:
    """An error frame's classes and controller status; ProtocolError if it is malformed."""
    if len(msg.data) != 8:
        raise ProtocolError(
            f"error frame with {len(msg.data)} data bytes, expected 8 (CAN_ERR_DLC)"
        )
    cls = msg.arbitration_id & 0x1FFFFFFF
    if cls & ~ERR_MASK:
        raise ProtocolError(
            f"error frame id 0x{cls:x} has bits outside the error classes 0x{ERR_MASK:x}"
        )
    crtl = msg.data[1] if cls & ERR_CRTL else 0
    parts = [name for bit, name in _CLASS_NAMES if cls & bit]
    if crtl:
        parts.append("controller: " + ", ".join(name for bit, name in _CRTL_NAMES if crtl & bit))
    fatal = bool(cls & _FATAL_CLASSES) or bool(crtl & _FATAL_CRTL)
    description = "; ".join(parts) if parts else "error frame without error class"
    return ErrorFrame(cls, crtl, fatal, description, float(msg.timestamp))


def error_frame(error_class: int, controller: int = 0) -> can.Message:
    """An error frame as a SocketCAN controller reports it (for the simulator and tests)."""
    data = bytearray(8)
    data[1] = controller
    return can.Message(
        arbitration_id=error_class, is_error_frame=True, is_extended_id=True, data=bytes(data)
    )


Frame = (
    CommandFrame
    | HeartbeatFrame
    | SetpointFrame
    | FeedbackFrame
    | LoadCellFrame
    | StatusFrame
    | ErrorFrame
)


# --- the protocol ------------------------------------------------------------------

_GROUP_KINDS = {  # kind -> (message name prefix, signal name pattern, frames)
    "setpoint": ("HostSetpoint", "Position{n}_um", GROUPS),
    "feedback": ("ActuatorFeedback", "Position{n}_um", GROUPS),
    "load_cell": ("LoadCell", "Force{n}_mN", GROUPS),
}


def default_dbc_path() -> Path:
    """``config/assembler_can.dbc`` beside the packaged ``config/assembler.yaml``."""
    return default_config_path().parent / "assembler_can.dbc"


class Protocol:
    """Encoder and decoder of every leg-bus frame.

    Build with :func:`load_protocol`. Thread-safe: it holds no mutable state.
    """

    def __init__(self, db: cantools.database.can.Database, source: str = "DBC"):
        self.db = db
        self.source = source
        self._by_id: dict[int, tuple[str, int, cantools.database.can.Message]] = {}
        self._groups: dict[str, list[cantools.database.can.Message]] = {}
        self._signals: dict[str, list[str]] = {}
        for kind, (prefix, pattern, count) in _GROUP_KINDS.items():
            self._signals[kind] = [pattern.format(n=n) for n in range(GROUP_LEGS)]
            self._groups[kind] = [
                self._message(f"{prefix}{g}", self._signals[kind], kind, g) for g in range(count)
            ]
        self._signals["status"] = [
            f"{s}{n}" for n in range(STATUS_LEGS) for s in ("State", "Fault")
        ]
        self._groups["status"] = [
            self._message(f"ActuatorStatus{g}", self._signals["status"], "status", g)
            for g in range(STATUS_GROUPS)
        ]
        self._command = self._message("HostCommand", ["Command"], "command", 0)
        self._heartbeat = self._message("HostHeartbeat", ["Counter"], "heartbeat", 0)
        for name, enum_type in (("State", ActuatorState), ("Fault", Fault)):
            for m in self._groups["status"]:
                for n in range(STATUS_LEGS):
                    self._check_choices(m, f"{name}{n}", enum_type)
        self._check_choices(self._command, "Command", Command)

    def _message(
        self, name: str, signals: list[str], kind: str, group: int
    ) -> cantools.database.can.Message:
        try:
            m = self.db.get_message_by_name(name)
        except KeyError:
            raise ProtocolError(f"{self.source}: message {name} is missing") from None
        have = sorted(s.name for s in m.signals)
        if have != sorted(signals):
            raise ProtocolError(
                f"{self.source}: {name} has signals {have}, expected {sorted(signals)}"
            )
        if m.is_extended_frame or m.is_fd or m.length > 8:
            raise ProtocolError(
                f"{self.source}: {name} must be a classic CAN frame with an 11-bit id"
            )
        self._by_id[m.frame_id] = (kind, group, m)
        return m

    def _check_choices(self, m, signal: str, enum_type: type[enum.IntEnum]) -> None:
        choices = {int(k): str(v) for k, v in (m.get_signal_by_name(signal).choices or {}).items()}
        if choices != {e.value: e.name for e in enum_type}:
            raise ProtocolError(
                f"{self.source}: {m.name}.{signal} values {choices} "
                f"do not match {enum_type.__name__}"
            )

    # -- description (bus load, limits, docs) --

    def _range(self, kind: str) -> tuple[float, float]:
        lows: list[float] = []
        highs: list[float] = []
        for m in self._groups[kind]:
            for name in self._signals[kind]:
                s = m.get_signal_by_name(name)
                if s.minimum is None or s.maximum is None:
                    raise ProtocolError(f"{self.source}: {m.name}.{name} has no [min|max] range")
                lows.append(s.minimum)
                highs.append(s.maximum)
        return max(lows), min(highs)

    @property
    def length_range(self) -> tuple[float, float]:
        """(min, max) m, the leg lengths every setpoint and feedback signal can carry."""
        lo, hi = zip(self._range("setpoint"), self._range("feedback"))
        return max(lo) / UM_PER_M, min(hi) / UM_PER_M

    @property
    def force_full_scale(self) -> float:
        """N, the largest |force| the LoadCell signals carry (a load cell saturates there)."""
        lo, hi = self._range("load_cell")
        return min(-lo, hi) / MN_PER_N

    @property
    def status_period(self) -> float:
        """s, the cycle time of the ActuatorStatus frames."""
        cycle_time = self.db.get_message_by_name("ActuatorStatus0").cycle_time
        if cycle_time is None:
            raise ProtocolError(f"{self.source}: ActuatorStatus0 has no cycle time")
        return cycle_time / 1000.0

    @property
    def messages(self) -> list[cantools.database.can.Message]:
        """Every frame of the protocol, by id."""
        return sorted((m for _, _, m in self._by_id.values()), key=lambda m: m.frame_id)

    # -- encoding --

    def _encode(self, m, values: dict[str, int], legs: range) -> can.Message:
        try:
            data = m.encode(values, scaling=False, strict=True)
        except (cantools.database.EncodeError, ValueError, KeyError) as e:
            raise ProtocolError(
                f"{m.name} (legs {leg_name(legs[0])}..{leg_name(legs[-1])}): {e}"
            ) from None
        return can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False)

    def _encode_groups(self, kind: str, raw: np.ndarray) -> list[can.Message]:
        raw = np.asarray(raw)
        if raw.shape != (NUM_LEGS,):
            raise ProtocolError(f"{kind}: expected {NUM_LEGS} values, got shape {raw.shape}")
        out = []
        for g, m in enumerate(self._groups[kind]):
            legs = range(g * GROUP_LEGS, (g + 1) * GROUP_LEGS)
            out.append(
                self._encode(m, {s: int(raw[k]) for s, k in zip(self._signals[kind], legs)}, legs)
            )
        return out

    def setpoints(self, lengths: np.ndarray) -> list[can.Message]:
        """(24,) m -> the 8 HostSetpoint frames."""
        return self._encode_groups("setpoint", meters_to_um(lengths))

    def feedback(self, lengths: np.ndarray) -> list[can.Message]:
        """(24,) m -> the 8 ActuatorFeedback frames."""
        return self._encode_groups("feedback", meters_to_um(lengths))

    def load_cells(self, forces: np.ndarray) -> list[can.Message]:
        """(24,) N -> the 8 LoadCell frames."""
        return self._encode_groups("load_cell", newtons_to_mN(forces))

    def status(self, states, faults) -> list[can.Message]:
        """24 ActuatorState and 24 Fault -> the 3 ActuatorStatus frames."""
        if len(states) != NUM_LEGS or len(faults) != NUM_LEGS:
            raise ProtocolError(
                f"status: expected {NUM_LEGS} states and faults, got {len(states)}, {len(faults)}"
            )
        out = []
        for g, m in enumerate(self._groups["status"]):
            legs = range(g * STATUS_LEGS, (g + 1) * STATUS_LEGS)
            values = {}
            for n, k in enumerate(legs):
                values[f"State{n}"] = int(ActuatorState(states[k]))
                values[f"Fault{n}"] = int(Fault(faults[k]))
            out.append(self._encode(m, values, legs))
        return out

    def command(self, command: Command) -> can.Message:
        return self._encode(self._command, {"Command": int(Command(command))}, range(NUM_LEGS))

    def heartbeat(self, counter: int) -> can.Message:
        """HostHeartbeat with ``counter`` (0..255; the caller wraps it)."""
        return self._encode(self._heartbeat, {"Counter": int(counter)}, range(NUM_LEGS))

    # -- decoding --

    def decode(self, msg: can.Message) -> Frame:
        """Any received frame -> its decoded form. Raises only ProtocolError."""
        if msg.is_error_frame:
            return decode_error_frame(msg)
        where = f"frame 0x{msg.arbitration_id:x}"
        if msg.is_fd:
            raise ProtocolError(f"{where}: CAN FD frame on a classic CAN bus")
        if msg.is_remote_frame:
            raise ProtocolError(f"{where}: remote frame; the protocol has none")
        if msg.is_extended_id:
            raise ProtocolError(f"{where}: extended (29-bit) id; the protocol uses 11-bit ids")
        try:
            kind, group, m = self._by_id[msg.arbitration_id]
        except KeyError:
            raise ProtocolError(f"{where}: unknown id") from None
        data = bytes(msg.data)
        if len(data) != m.length or msg.dlc != m.length:
            raise ProtocolError(
                f"{m.name} (0x{m.frame_id:x}): {len(data)} data bytes (dlc {msg.dlc}), "
                f"expected {m.length}"
            )
        # cannot fail at the right length; without choices or scaling the values are numbers
        raw = cast("dict[str, float]", m.decode(data, decode_choices=False, scaling=False))
        t = float(msg.timestamp)
        if kind in _GROUP_KINDS:
            values = np.array([raw[s] for s in self._signals[kind]], dtype=float)
            if kind == "load_cell":
                return LoadCellFrame(group, mN_to_newtons(values), t)
            cls = SetpointFrame if kind == "setpoint" else FeedbackFrame
            return cls(group, um_to_meters(values), t)
        if kind == "status":
            states = tuple(
                self._enum(ActuatorState, m, f"State{n}", raw) for n in range(STATUS_LEGS)
            )
            faults = tuple(self._enum(Fault, m, f"Fault{n}", raw) for n in range(STATUS_LEGS))
            return StatusFrame(group, states, faults, t)
        if kind == "command":
            return CommandFrame(self._enum(Command, m, "Command", raw), t)
        return HeartbeatFrame(int(raw["Counter"]), t)

    @staticmethod
    def _enum(enum_type, m, signal: str, raw: dict):
        try:
            return enum_type(int(raw[signal]))
        except ValueError:
            raise ProtocolError(
                f"{m.name}.{signal}: undefined value {raw[signal]} "
                f"(defined: {', '.join(f'{e.value} {e.name}' for e in enum_type)})"
            ) from None


def load_protocol(path: str | os.PathLike | None = None) -> Protocol:
    """Load and check a DBC; ``None`` means the packaged ``config/assembler_can.dbc``."""
    path = Path(path) if path is not None else default_dbc_path()
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except OSError as e:
        raise ProtocolError(f"{path}: cannot read ({e.strerror})") from None
    except cantools.database.Error as e:
        raise ProtocolError(f"{path}: not a valid DBC ({str(e).splitlines()[0]})") from None
    assert isinstance(db, cantools.database.can.Database)  # database_format="dbc"
    return Protocol(db, str(path))
