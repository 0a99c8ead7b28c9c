"""The HostCommand in flight, resent until the actuators confirm it.

A device may miss a HostCommand frame, so the one in flight goes out again every
ActuatorStatus period until the status frames received after its first send confirm it:
DISABLE when every actuator reports DISABLED, QUICK_STOP when none reports ENABLED any
more. ENABLE is confirmed only when all 24 report ENABLED, within command_timeout; the
enable request waiting for that is answered then (:meth:`HostCommands.enable_outcome`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses

import numpy as np

from assembler_ros.can.legs import NUM_LEGS, names_of
from assembler_ros.can.protocol import ActuatorState, Command
from assembler_ros.driver.measurements import Measurements
from assembler_ros.driver.request_queue import RequestQueue, Result


@dataclasses.dataclass
class _PendingCommand:
    """A command and the monotonic s of its first and latest send (None before the first)."""

    command: Command
    first: float | None = None
    last: float | None = None


def confirmed(command: Command, since: float, m: Measurements) -> bool:
    """Every actuator's status since ``since`` (monotonic s) confirms DISABLE or QUICK_STOP."""
    seen = np.all(m.received["status"] > since)
    if command is Command.DISABLE:
        return bool(seen and np.all(m.states == ActuatorState.DISABLED))
    return bool(seen and not np.any(m.states == ActuatorState.ENABLED))


class HostCommands:
    """The HostCommand in flight (control thread), and the enable request waiting on ENABLE.

    Args:
        requests: the queue that delivers the enable request's answer.
        status_period: s, the ActuatorStatus period: the resend interval.
    """

    def __init__(self, requests: RequestQueue, status_period: float):
        self._requests = requests
        self._status_period = status_period
        self._pending: _PendingCommand | None = None
        self._waiter: concurrent.futures.Future | None = None

    def issue(self, command: Command) -> None:
        """Send ``command`` from the next cycle on, in place of the one in flight."""
        self._pending = _PendingCommand(command)

    def enable(self, waiter: concurrent.futures.Future) -> None:
        """Issue ENABLE; ``waiter`` is answered by :meth:`answer_enable`."""
        self.issue(Command.ENABLE)
        self._waiter = waiter

    def to_send(self, m: Measurements, now: float) -> Command | None:
        """The command to send this cycle (monotonic s ``now``): the one in flight, at most
        every status period, until it is confirmed (ENABLE: by :meth:`enable_outcome`)."""
        pc = self._pending
        if pc is None:
            return None
        if (
            pc.first is not None
            and pc.command is not Command.ENABLE
            and confirmed(pc.command, pc.first, m)
        ):
            self._pending = None
            return None
        if pc.last is None or now - pc.last >= self._status_period:
            pc.first = now if pc.first is None else pc.first
            pc.last = now
            return pc.command
        return None

    def enable_outcome(
        self, m: Measurements, now: float, timeout: float, tolerated: np.ndarray | None = None
    ) -> Result | None:
        """While ENABLE is in flight: ok once all 24 actuators report ENABLED since its first
        send (then it is done), failed ``timeout`` s after that send with the legs that did
        not confirm; None meanwhile. ``tolerated`` (24,) bool: legs (the locked ones) that
        may report FAULT instead."""
        pc = self._pending
        if pc is None or pc.command is not Command.ENABLE or pc.first is None:
            return None
        enabled = m.states == ActuatorState.ENABLED
        faulted = np.zeros_like(enabled)
        if tolerated is not None:
            faulted = tolerated & (m.states == ActuatorState.FAULT)
        if np.all((enabled | faulted) & (m.received["status"] > pc.first)):
            self._pending = None
            if not np.any(faulted):
                return Result(
                    True, "enabled: all 24 actuators confirm, holding the measured lengths"
                )
            legs = np.flatnonzero(faulted)
            return Result(
                True,
                f"enabled: {NUM_LEGS - len(legs)} actuators confirm, the locked "
                f"{names_of(legs)} report {m.describe_leg_state(legs[0])} (tolerated); "
                "holding the measured lengths",
            )
        if now - pc.first > timeout:
            late = np.flatnonzero(~((enabled | faulted) & (m.received["status"] > pc.first)))
            return Result(
                False,
                f"enable not confirmed within {timeout} s by {names_of(late)} "
                f"({m.describe_leg_state(late[0])})",
            )
        return None

    def answer_enable(self, result: Result) -> None:
        """Answer the waiting enable request, if any, with ``result``."""
        if self._waiter is not None:
            self._requests.answer(self._waiter, result)
            self._waiter = None
