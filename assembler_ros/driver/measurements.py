"""What the legs last reported, and when: the driver's view of the hardware.

Updated by the control thread from decoded frames. Each leg keeps its measured length
(m), a velocity estimate (m/s, the difference of the last two feedback samples over
their bus timestamps), its load-cell force (N, compression positive), its actuator state
and fault code, and per stream the host's monotonic receive time (for staleness) and the
bus timestamp (epoch s, for stamping JointState at CAN receive time). Arrays are (24,).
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
                dt = frame.timestamp - self.stamps["feedback"][legs]
                previous = self.positions[legs]
                known = np.isfinite(previous) & (dt > 0)
                self.velocities[legs] = np.where(known, (frame.positions - previous) / np.where(known, dt, 1.0), 0.0)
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
