"""What the legs last reported, and when: the driver's view of the hardware.

Updated by the control thread from decoded frames. Each leg keeps its measured length
(m), a velocity estimate (m/s: the least-squares slope of its last VELOCITY_SAMPLES
feedback samples over their bus timestamps, within VELOCITY_WINDOW), its load-cell force
(N, compression positive), its actuator state and fault code, and per stream the host's
monotonic receive time (for staleness) and the bus timestamp (epoch s, for stamping
JointState at CAN receive time). Arrays are (24,).
"""

from __future__ import annotations

import numpy as np

from assembler_ros.can.legs import NUM_LEGS
from assembler_ros.can.protocol import (
    GROUP_LEGS,
    STATUS_LEGS,
    ActuatorState,
    Fault,
    FeedbackFrame,
    LoadCellFrame,
    StatusFrame,
)

STREAMS = ("feedback", "load_cell", "status")
# The difference of the last two samples read twice the real speed under load: a device
# answering two heartbeats back to back sends lengths 20 us apart, and 1 um of wire
# rounding over 20 us is 0.05 m/s. A fit over 8 samples (70 ms at 100 Hz) is not fooled;
# it lags the motion by half its span.
VELOCITY_SAMPLES = 8
# s: older samples are left out (a leg heard again after a silence starts afresh)
VELOCITY_WINDOW = 0.1
UNKNOWN = -1  # state / fault before any status frame


class Measurements:
    """Latest per-leg data. ``received[stream]`` is (24,) monotonic s (-inf before any frame)."""

    def __init__(self) -> None:
        self.positions = np.full(NUM_LEGS, np.nan)
        self.velocities = np.zeros(NUM_LEGS)
        self.forces = np.full(NUM_LEGS, np.nan)
        self.states = np.full(NUM_LEGS, UNKNOWN)
        self.faults = np.full(NUM_LEGS, UNKNOWN)
        self.received = {s: np.full(NUM_LEGS, -np.inf) for s in STREAMS}
        self.stamps = {s: np.zeros(NUM_LEGS) for s in STREAMS}
        self._history_t = np.full((VELOCITY_SAMPLES, NUM_LEGS), np.nan)  # bus timestamps, epoch s
        self._history_p = np.full((VELOCITY_SAMPLES, NUM_LEGS), np.nan)  # lengths, m

    def update(self, frame: FeedbackFrame | LoadCellFrame | StatusFrame, now: float) -> None:
        """Take in one decoded device frame received at monotonic time ``now``."""
        if isinstance(frame, StatusFrame):
            legs = slice(frame.group * STATUS_LEGS, (frame.group + 1) * STATUS_LEGS)
            self.states[legs] = [int(s) for s in frame.states]
            self.faults[legs] = [int(f) for f in frame.faults]
            stream = "status"
        else:
            legs = slice(frame.group * GROUP_LEGS, (frame.group + 1) * GROUP_LEGS)
            if isinstance(frame, FeedbackFrame):
                for history, value in (
                    (self._history_t, frame.timestamp),
                    (self._history_p, frame.positions),
                ):
                    history[:-1, legs] = history[1:, legs]
                    history[-1, legs] = value
                self.velocities[legs] = _slope(self._history_t[:, legs], self._history_p[:, legs])
                self.positions[legs] = frame.positions
                stream = "feedback"
            else:
                self.forces[legs] = frame.forces
                stream = "load_cell"
        self.received[stream][legs] = now
        self.stamps[stream][legs] = frame.timestamp

    def ages(self, stream: str, now: float) -> np.ndarray:
        """(24,) s since each leg's last frame of ``stream`` (inf if none yet)."""
        return now - self.received[stream]

    def all_in_state(self, state: ActuatorState, since: float) -> bool:
        """Every actuator reported ``state`` in a status frame received after ``since``."""
        return bool(np.all((self.states == state) & (self.received["status"] > since)))

    def describe_leg_state(self, k: int) -> str:
        """``"quick_stop (heartbeat_timeout)"`` for leg k, or ``"unknown"``."""
        if self.states[k] == UNKNOWN:
            return "unknown"
        state = ActuatorState(self.states[k]).name.lower()
        fault = Fault(self.faults[k])
        return state if fault is Fault.NONE else f"{state} ({fault.name.lower()})"


def _slope(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Least-squares slope dp/dt per column of (S, L) samples, the newest last, using those
    within VELOCITY_WINDOW of the newest; 0 where fewer than two distinct times remain."""
    age = t - t[-1]  # relative times: epoch seconds squared would lose the microseconds
    recent = np.isfinite(age) & (age >= -VELOCITY_WINDOW)
    n = np.maximum(recent.sum(axis=0), 1)
    dt = np.where(recent, age - np.where(recent, age, 0.0).sum(axis=0) / n, 0.0)
    dp = np.where(recent, p - np.where(recent, p, 0.0).sum(axis=0) / n, 0.0)
    spread = (dt * dt).sum(axis=0)
    return np.where(spread > 0, (dt * dp).sum(axis=0) / np.where(spread > 0, spread, 1.0), 0.0)
