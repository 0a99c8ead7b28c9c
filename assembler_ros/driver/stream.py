"""The setpoint stream: what the control loop last sent, which the next send is judged by.

The guard measures each step from the last sent set, a stop brakes from it, and the
path check compares the measured lengths with the last STALE_CYCLES sets (the feedback
answers one of them, up to that many cycles late). Arrays are (24,) m or m/s.
"""

from __future__ import annotations

import collections
import time

import numpy as np

from assembler_ros.can.legs import NUM_LEGS
from assembler_ros.driver.config import STALE_CYCLES, DriverConfig
from assembler_ros.driver.setpoints import brake, setpoint_violation


class SetpointStream:
    """The last sent setpoints (None until the first after an enable), their velocities, when
    they went out (``time`` monotonic s, ``stamp`` epoch s; 0 before any), and the last
    ``window`` sets. Control thread only; the arrays are kept, not copied."""

    def __init__(self, window: int = STALE_CYCLES):
        self.last: np.ndarray | None = None
        self.velocities = np.zeros(NUM_LEGS)
        self.time = 0.0
        self.stamp = 0.0
        self._recent: collections.deque[np.ndarray] = collections.deque(maxlen=window)

    def sent(self, setpoints: np.ndarray, velocities: np.ndarray, now: float) -> None:
        """Record the set sent at monotonic ``now``."""
        self.last, self.velocities, self.time, self.stamp = setpoints, velocities, now, time.time()
        self._recent.append(setpoints)

    def restart(self) -> None:
        """Start afresh (an enable): the next set has no previous step, nor a path behind it."""
        self.last = None
        self._recent.clear()

    def recent(self) -> np.ndarray:
        """The last ``window`` sets sent, (W, 24), oldest first: the path check's window."""
        return np.array(self._recent)

    def violation(self, setpoints: np.ndarray, now: float, config: DriverConfig) -> str | None:
        """Why ``setpoints`` must not follow the last set at ``now``, or None (the guard)."""
        return setpoint_violation(setpoints, self.last, now - self.time, config)

    def brake(self, now: float, config: DriverConfig) -> tuple[np.ndarray, np.ndarray]:
        """The stop ramp's next (setpoints, velocities) from the last set, at ``now``."""
        # the driver stops only an execution, which starts after a setpoint went out
        assert self.last is not None
        # the guard's cap: no jump after a freeze
        dt = min(now - self.time, config.step_interval_max)
        return brake(self.last, self.velocities, dt, config.acceleration_max)
