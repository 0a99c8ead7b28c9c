"""What the nodes and the client share: QoS profiles, timer bounds, diagnostics, severity
logging, throttling, the ``main()`` of a node process and a background spinner
(parameters: nodes.parameters)."""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Hashable
from typing import Any, Callable

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from assembler_ros.core.config import ConfigError

#: Streams (measured state, /diagnostics): a late joiner must not take an old sample for a
#: current one.
STATE_QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
#: Results (plans): the last one reaches subscribers that join later.
LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)

SPIN_PERIOD = 0.1  # s: the longest a BackgroundSpinner takes to notice stop()
SPIN_STOP_TIMEOUT = 5.0  # s for the spinner thread and executor to wind down
#: s, the range of a node timer's period: rclpy keeps it in int64 ns (1e12 s overflows and
#: kills the node), and a Python timer much faster than 100 Hz takes the GIL from the work.
TIMER_PERIOD_MIN, TIMER_PERIOD_MAX = 0.01, 3600.0


def diagnostic_status(
    level: bytes, name: str, message: str, values: dict[str, Any] | None = None
) -> DiagnosticStatus:
    """One /diagnostics entry; ``level`` is DiagnosticStatus.OK / WARN / ERROR / STALE."""
    return DiagnosticStatus(
        level=level,
        name=name,
        message=message,
        hardware_id="assembler",
        values=[KeyValue(key=k, value=str(v)) for k, v in (values or {}).items()],
    )


def level_name(level: bytes) -> str:
    """OK / WARN / ERROR / STALE of a diagnostic level."""
    return {
        DiagnosticStatus.OK: "OK",
        DiagnosticStatus.WARN: "WARN",
        DiagnosticStatus.ERROR: "ERROR",
    }.get(level, "STALE")


def diagnostic_array(stamp: Time, *statuses: DiagnosticStatus) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = stamp
    return msg


def log_at_level(logger: RcutilsLogger, level: int | bytes, text: str) -> None:
    """Log ``text`` at the severity of a diagnostic ``level`` (an int, such as the driver's
    Level, or DiagnosticStatus bytes): OK info, WARN warning, anything worse error."""
    severity = level[0] if isinstance(level, bytes) else int(level)
    # one call site per severity: rclpy refuses a call site whose severity changes
    if severity == DiagnosticStatus.OK[0]:
        logger.info(text)
    elif severity == DiagnosticStatus.WARN[0]:
        logger.warning(text)
    else:
        logger.error(text)


class Throttle:
    """Whether to publish now: at once when ``key`` (e.g. the levels reported) differs from
    the last published one, otherwise once ``period`` s have passed since the last."""

    def __init__(self) -> None:
        self._key: Hashable = object()  # equal to no key: the first call is due
        self._last = -math.inf

    def due(self, period: float, key: Hashable = None) -> bool:
        """True (and counted as published) when due; monotonic time."""
        now = time.monotonic()
        if key == self._key and now - self._last < period:
            return False
        self._key, self._last = key, now
        return True


def run_node(
    make: Callable[[], Node],
    name: str,
    args: list[str] | None = None,
    threads: int = 4,
    errors: tuple[type[Exception], ...] = (),
) -> int:
    """``main()`` of a one-node process: init, spin ``make()`` until Ctrl-C / SIGTERM (exit 0),
    or exit 2 with one line on a bad configuration (ConfigError, ParameterException or one
    of ``errors``). ``threads`` > 1 spins a MultiThreadedExecutor, 1 a single thread.
    A node with a ``shutdown()`` method has it run in ``finally`` (rclpy skips on_shutdown
    on a signal); a string it returns is printed, e.g. the leg driver's safe-stop summary."""
    rclpy.init(args=args)
    bad_config: tuple[type[Exception], ...] = (
        ConfigError,
        rclpy.exceptions.ParameterException,
        *errors,
    )
    node = None
    executor = (
        MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
    )
    rc = 0
    try:
        node = make()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except bad_config as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        rc = 2
    except Exception:
        if rclpy.ok():
            raise
        # a signal between start-up and spin shut the context down under add_node/spin: a Ctrl-C
    finally:
        executor.shutdown()
        if node is not None:
            summary = node.shutdown() if hasattr(node, "shutdown") else None
            if summary:
                print(f"{name}: {summary}", file=sys.stderr, flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


class BackgroundSpinner:
    """``executor`` spun on a daemon thread until :meth:`stop`.

    It spins with ``spin_once`` in a loop of its own, so ``stop`` ends the loop and joins the
    thread *before* shutting the executor down: rclpy's ``Executor.shutdown`` destroys the
    guard conditions a thread still inside ``spin()`` may be waiting on (an AttributeError in
    that thread at every close)."""

    def __init__(self, executor: Executor, name: str) -> None:
        self.executor = executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> "BackgroundSpinner":
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and self.executor.context.ok():
                self.executor.spin_once(timeout_sec=SPIN_PERIOD)
        except ExternalShutdownException:  # the context went down (Ctrl-C): the process is ending
            pass

    def stop(self, timeout: float = SPIN_STOP_TIMEOUT) -> None:
        self._stop.set()
        self._thread.join(timeout)
        self.executor.shutdown(timeout_sec=timeout)
