"""The driver's event log and its bus notices.

:class:`EventLog` numbers the log-worthy events (faults, state changes) 1, 2, ... and keeps
the last EVENT_HISTORY: the control thread appends, any thread (the node's log relay)
reads what came after the last number it saw. :class:`Notices` holds the non-fatal bus
notices (a malformed frame, a controller warning) by kind: logged once when one appears,
reported as a condition until NOTICE_HOLD s pass without it recurring.
"""

from __future__ import annotations

import collections
import threading
import time

from assembler_ros.driver.safety import Action, Condition, Level

EVENT_HISTORY = 200  # events kept for a reader that falls behind
# s a non-fatal bus notice (malformed frame, controller warning) stays in the diagnostics
NOTICE_HOLD = 2.0

Event = tuple[int, Level, str]  # (sequence number, level, text)


class EventLog:
    """The last ``size`` events, numbered from 1; thread-safe."""

    def __init__(self, size: int = EVENT_HISTORY):
        self._events: collections.deque[Event] = collections.deque(maxlen=size)
        self._seq = 0
        self._lock = threading.Lock()

    def append(self, level: Level, text: str) -> None:
        with self._lock:
            self._seq += 1
            self._events.append((self._seq, level, text))

    def since(self, seq: int) -> list[Event]:
        """The kept events numbered above ``seq``, oldest first."""
        with self._lock:
            return [e for e in self._events if e[0] > seq]


class Notices:
    """The current bus notices by kind (control thread only); each new one goes to ``log``."""

    def __init__(self, log: EventLog, hold: float = NOTICE_HOLD):
        self._log = log
        self._hold = hold
        self._notices: dict[str, tuple[float, str, Level]] = {}

    def post(self, key: str, text: str, level: Level = Level.WARN) -> None:
        """Note a ``key`` notice now: logged if none of its kind is current, else refreshed."""
        if key not in self._notices:
            self._log.append(level, text)
        self._notices[key] = (time.monotonic(), text, level)

    def report(self, now: float, conditions: list[Condition]) -> None:
        """Append the current notices to ``conditions`` (in place: the loop calls this each
        cycle) and forget those last posted more than ``hold`` s before ``now``."""
        for key, (t, text, level) in list(self._notices.items()):
            if now - t > self._hold:
                del self._notices[key]
            else:
                conditions.append(Condition(level, Action.NONE, text))
