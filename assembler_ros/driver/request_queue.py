"""Work handed from any thread to the control thread, answered through a Future.

A caller queues a handler and waits (bounded) for its :class:`Result`; the control thread
runs the queued handlers at the start of a cycle and hands the answers back only after
the cycle, once its snapshot shows what the handlers did. A handler may answer later
(``PENDING``: an enable answers when the actuators confirm) through :meth:`answer`.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import queue
from collections.abc import Callable

log = logging.getLogger(__name__)

PENDING = object()  # a handler's return value: it answers later, through RequestQueue.answer


@dataclasses.dataclass(frozen=True)
class Result:
    ok: bool
    message: str


class RequestQueue:
    """Handlers ``fn(now, *args)`` queued by any thread, run by the control thread."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._answers: list[tuple[concurrent.futures.Future, Result]] = []

    def call(
        self,
        fn: Callable,
        args: tuple,
        timeout: float,
        grace: float,
        fut: concurrent.futures.Future | None = None,
    ) -> Result:
        """Queue ``fn(now, *args)`` and wait up to ``timeout`` s for its Result (through ``fut``,
        given when the handler needs it to answer later). One that has not started by then
        is cancelled; one already running is waited for ``grace`` s more."""
        fut = fut or concurrent.futures.Future()
        self._queue.put((fn, args, fut))
        try:
            return fut.result(timeout)
        except concurrent.futures.TimeoutError:
            if fut.cancel():  # never started: it will not run later behind the caller's back
                return Result(False, "the control loop did not answer in time")
            return fut.result(grace)

    def serve(self, now: float) -> None:
        """Run every queued handler (control thread); their answers wait for :meth:`deliver`."""
        while True:
            try:
                fn, args, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                result = fn(now, *args)
            except Exception as e:
                log.exception("request %s failed", fn.__name__)
                result = Result(False, f"internal error: {e!r}")
            if result is not PENDING:
                self.answer(fut, result)

    def answer(self, fut: concurrent.futures.Future, result: Result) -> None:
        """Answer ``fut`` at the next :meth:`deliver`."""
        self._answers.append((fut, result))

    def deliver(self) -> None:
        """Hand the answers to their callers (control thread, after the cycle's snapshot)."""
        answers, self._answers = self._answers, []
        for fut, result in answers:
            fut.set_result(result)

    def close(self, reason: str) -> None:
        """Deliver what is answered, and fail what is still queued with ``reason``."""
        self.deliver()
        while True:
            try:
                _, _, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                fut.set_result(Result(False, reason))
