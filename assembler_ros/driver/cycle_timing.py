"""Control-cycle timing: achieved rate, period jitter and work time over a sliding window.

Period jitter is ``|actual period - nominal period|`` between consecutive cycle starts;
work is the time from a cycle's start to the end of its sends. Times in s.
"""

from __future__ import annotations

import collections
import dataclasses
import threading

import numpy as np


@dataclasses.dataclass(frozen=True)
class TimingStats:
    """Over the last ``window`` cycles (zeros before two cycles).

    cycles: cycles run since start; rate_hz: achieved; jitter_p50/p99/max: s;
    work_p99: s; overruns: cycles since start whose deadline had already passed by a
    whole period (skipped, not caught up).
    """

    cycles: int
    window: int
    rate_hz: float
    jitter_p50: float
    jitter_p99: float
    jitter_max: float
    work_p99: float
    overruns: int


class CycleTimer:
    """Records cycle starts and work times (the control thread writes, any thread reads stats)."""

    def __init__(self, period: float, window: int = 2000):
        self.period = period
        self._lock = threading.Lock()
        self._starts: collections.deque[float] = collections.deque(maxlen=window + 1)
        self._work: collections.deque[float] = collections.deque(maxlen=window)
        self.cycles = 0
        self.overruns = 0

    def reset(self, period: float) -> None:
        """Start a new window at another period (a rate change)."""
        with self._lock:
            self.period = period
            self._starts.clear()
            self._work.clear()

    def started(self, t: float) -> None:
        with self._lock:
            self._starts.append(t)
            self.cycles += 1

    def finished(self, t: float) -> None:
        with self._lock:
            if self._starts:
                self._work.append(t - self._starts[-1])

    def overran(self, skipped: int) -> None:
        with self._lock:
            self.overruns += skipped

    def stats(self) -> TimingStats:
        with self._lock:
            starts = np.array(self._starts)
            work = np.array(self._work) if self._work else np.zeros(1)
        if starts.size < 2:
            return TimingStats(self.cycles, 0, 0.0, 0.0, 0.0, 0.0, 0.0, self.overruns)
        periods = np.diff(starts)
        jitter = np.abs(periods - self.period)
        return TimingStats(
            self.cycles,
            periods.size,
            periods.size / (starts[-1] - starts[0]),
            float(np.percentile(jitter, 50)),
            float(np.percentile(jitter, 99)),
            float(jitter.max()),
            float(np.percentile(work, 99)),
            self.overruns,
        )
