"""Bus-load arithmetic for the leg bus: worst-case bits per frame times frame rates.

A classic CAN data frame with an 11-bit id and ``s`` data bytes takes at most
``55 + 10 s`` bit times on the wire (Davis, Burns, Bril, Lukkien 2007, eq. 4): 47 fixed
bits (SOF, id, RTR, IDE, r0, DLC, CRC, delimiters, ACK, EOF and the 3-bit interframe
space) plus ``8 s`` data bits, plus the worst case of one stuff bit per 4 bits over the
34 + 8 s stuffed bits. Frame rates come from the DBC's send types:

- ``ControlCycle``: once per control cycle, ``rate_hz``;
- ``Cyclic``: every ``GenMsgCycleTime`` ms;
- ``OnEvent``: budgeted at its resend interval ``GenMsgCycleTime`` ms (the worst case).
"""

from __future__ import annotations

import dataclasses

from assembler_ros.can.protocol import Protocol, ProtocolError

DEFAULT_BITRATE = 1_000_000  # bit/s
DEFAULT_MAX_LOAD = 0.7  # share of the bitrate the driver may plan to use
FRAME_BITS_FIXED = 55  # bit times of a frame without data, worst-case stuffing (docstring)
FRAME_BITS_PER_BYTE = 10  # bit times per data byte: 8 bits and worst-case stuffing


def frame_bits(dlc: int) -> int:
    """Worst-case bit times of a classic 11-bit-id data frame with ``dlc`` bytes (0..8)."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {dlc}")
    return FRAME_BITS_FIXED + FRAME_BITS_PER_BYTE * dlc


@dataclasses.dataclass(frozen=True)
class FrameLoad:
    """One frame of the protocol: rate_hz in frames/s, bits_per_s its worst-case share;
    per_cycle when it is sent once per control cycle (its rate is the control rate)."""

    name: str
    frame_id: int
    dlc: int
    rate_hz: float
    bits_per_s: float
    per_cycle: bool


@dataclasses.dataclass(frozen=True)
class BusLoad:
    """Planned load of a control rate.

    ``load`` is bits_per_s / bitrate; ``ok`` is load <= max_load.
    """

    rate_hz: float
    bitrate: int
    max_load: float
    frames: tuple[FrameLoad, ...]
    frames_per_s: float
    bits_per_s: float
    load: float
    ok: bool

    @property
    def max_rate_hz(self) -> float:
        """The highest control rate within max_load (the per-cycle frames scale with it)."""
        per_cycle = sum(f.bits_per_s for f in self.frames if f.per_cycle) / self.rate_hz
        fixed = sum(f.bits_per_s for f in self.frames if not f.per_cycle)
        return (self.max_load * self.bitrate - fixed) / per_cycle

    def describe(self) -> str:
        verdict = "within" if self.ok else "EXCEEDS"
        return (
            f"bus load {100 * self.load:.1f}% of {self.bitrate / 1e6:g} Mbit/s "
            f"at {self.rate_hz:g} Hz "
            f"({self.frames_per_s:.0f} frames/s, {self.bits_per_s / 1e3:.1f} kbit/s worst case), "
            f"{verdict} the {100 * self.max_load:.0f}% limit (max rate {self.max_rate_hz:.0f} Hz)"
        )


def frame_rate(message, rate_hz: float) -> float:
    """Frames per second of one DBC message at control rate ``rate_hz``."""
    if message.send_type == "ControlCycle":
        return rate_hz
    if message.send_type in ("Cyclic", "OnEvent") and message.cycle_time:
        return 1000.0 / message.cycle_time
    raise ProtocolError(
        f"{message.name}: send type {message.send_type!r} with cycle time "
        f"{message.cycle_time!r} ms has no rate (need ControlCycle, or Cyclic/OnEvent with a time)"
    )


def bus_load(
    protocol: Protocol,
    rate_hz: float,
    bitrate: int = DEFAULT_BITRATE,
    max_load: float = DEFAULT_MAX_LOAD,
) -> BusLoad:
    """Worst-case load of every frame of the protocol at control rate ``rate_hz``."""
    if not rate_hz > 0 or not bitrate > 0:
        raise ValueError(f"need rate_hz > 0 and bitrate > 0, got {rate_hz} and {bitrate}")
    frames = tuple(
        FrameLoad(
            m.name,
            m.frame_id,
            m.length,
            r,
            r * frame_bits(m.length),
            m.send_type == "ControlCycle",
        )
        for m in protocol.messages
        for r in [frame_rate(m, rate_hz)]
    )
    bits = sum(f.bits_per_s for f in frames)
    return BusLoad(
        rate_hz,
        bitrate,
        max_load,
        frames,
        sum(f.rate_hz for f in frames),
        bits,
        bits / bitrate,
        bits / bitrate <= max_load,
    )
