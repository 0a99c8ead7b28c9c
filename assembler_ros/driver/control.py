"""The leg driver: a control-loop thread that streams the 24 setpoints over CAN.

Every cycle (``rate_hz``, on its own thread, deadlines on the monotonic clock) the loop
serves the queued requests, runs the safety monitor, computes the setpoints of its mode
(hold, the interpolated trajectory, or the braking ramp), passes them through the guard,
sends the 8 HostSetpoint frames, any pending HostCommand and the HostHeartbeat, and
publishes an immutable :class:`Snapshot`. Between deadlines it receives and decodes
frames. All driver state is owned by this thread: the public methods queue a request and
wait (bounded) for the loop's answer, so callers (ROS callbacks) never touch it.

Requests: :meth:`LegDriver.submit` (validate and load a trajectory; one at a time: a
trajectory that arrives while one executes is rejected, one that is loaded but not
started is replaced), :meth:`execute`, :meth:`stop`, :meth:`stop_request` (the stop another
node asks for, with its reason), :meth:`enable`, :meth:`lock` (the locked legs of the
degraded mode, ``driver.locks``), :meth:`reconfigure`, :meth:`safe_stop`. Each returns a
:class:`Result` with a reason.
What a caller's thread needs of the driver's state (the busy check, execute's plan) it
reads from the snapshot.

Its parts: ``request_queue`` (the hand-over to the loop), ``commands`` (the HostCommand
in flight), ``goals`` (each trajectory's fate), ``events`` (the event log, the bus
notices), ``stream`` (the setpoints sent), ``safety`` (the modes and their transitions,
the monitor).
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import gc
import logging
import os
import sys
import threading
import time
import uuid
from collections.abc import Sequence

import can
import numpy as np

from assembler_ros.can.bus_load import BusLoad
from assembler_ros.can.legs import NUM_LEGS, names_of
from assembler_ros.can.protocol import (
    ActuatorState,
    Command,
    ErrorFrame,
    FeedbackFrame,
    LoadCellFrame,
    Protocol,
    ProtocolError,
    StatusFrame,
)
from assembler_ros.driver.commands import HostCommands
from assembler_ros.driver.config import STALE_CYCLES, DriverConfig, packaged_protocol
from assembler_ros.driver.cycle_timing import CycleTimer, TimingStats
from assembler_ros.driver.events import Event, EventLog, Notices
from assembler_ros.driver.goals import Goal, GoalHistory, GoalState
from assembler_ros.driver.locks import (
    LockError,
    Locks,
    parse_request,
    trajectory_violation,
    unlock_refusal,
)
from assembler_ros.driver.measurements import Measurements
from assembler_ros.driver.request_queue import PENDING, RequestQueue, Result
from assembler_ros.driver.safety import (
    TRACKING,
    TRANSITIONS,
    Action,
    Condition,
    Execution,
    Level,
    Mode,
    monitor,
)
from assembler_ros.driver.setpoints import setpoint_violation
from assembler_ros.driver.stream import SetpointStream
from assembler_ros.driver.trajectory import (
    Plan,
    Trajectory,
    TrajectoryError,
    TrajectoryPoint,
    validate,
)

log = logging.getLogger(__name__)

SWITCH_INTERVAL = 0.0005  # s, longest GIL hold another thread gets before yielding to the loop
DRAIN_LIMIT = 100  # frames handled after a late cycle's deadline (4 cycles of the 25-frame layout)
CLOSE_TIMEOUT = 2.0  # s for the control thread to finish its cycle and exit
SAFE_STOP_TIMEOUT = 3.0  # s to brake to rest and see every actuator DISABLED
REQUEST_CYCLES = 10  # control periods a request may wait for the loop to pick it up ...
REQUEST_MARGIN = 0.5  # s ... plus this, for a loop stalled by a busy machine
COMMAND_GRACE = 1.0  # s beyond command_timeout for a running request (enable) to answer
HEARTBEAT_WRAP = 256  # the HostHeartbeat counter is one byte
STOP_REASON_MAX = 500  # characters of a stop request's reason: one log line, not a document
STOP_REQUEST_REFUSED = "stop request refused: "  # how a refused stop request's answer begins


def stop_request_refusal(reason: object) -> str | None:
    """Why a stop request giving ``reason`` is refused (a reason the status and the log can
    carry: a non-empty line of at most STOP_REASON_MAX characters), or None."""
    if not isinstance(reason, str) or not reason.strip():
        return f"{STOP_REQUEST_REFUSED}no reason given (say why the driver should stop)"
    if len(reason) > STOP_REASON_MAX:
        return (
            f"{STOP_REQUEST_REFUSED}a reason of {len(reason)} characters, more than "
            f"{STOP_REASON_MAX}: {reason[:60]!r}..."
        )
    if not reason.isprintable():
        return f"{STOP_REQUEST_REFUSED}the reason is not one printable line: {reason[:60]!r}"
    return None


@dataclasses.dataclass(frozen=True, eq=False)
class Snapshot:
    """The driver's state after a cycle. Arrays are (24,) copies, SI units.

    feedback_stamp: epoch s CAN receive time of the oldest of the 24 legs' latest feedback
    and load-cell frames (0 until every leg has both): it advances only when every leg
    has reported again, so a silent leg never passes for a current one. setpoint_stamp:
    epoch s of the last setpoint send (0 before any). hold: the setpoint held in HOLD, where
    an execution starts (None when nothing is held). trajectory: the one loaded and waiting
    for execute (the driver's own, never modified), or None. revision grows whenever the
    mode, latch, goals, last rejection or locked legs change. locks: the locked legs (a new
    object on every change); lock_result: the answer to the last lock request (None before
    one).
    """

    mode: Mode
    latch: Condition | None
    conditions: tuple[Condition, ...]
    positions: np.ndarray
    velocities: np.ndarray
    forces: np.ndarray
    states: np.ndarray
    feedback_stamp: float
    setpoints: np.ndarray | None
    setpoint_velocities: np.ndarray | None
    setpoint_stamp: float
    hold: np.ndarray | None
    goals: tuple[Goal, ...]
    trajectory: Trajectory | None
    last_rejection: str
    counters: dict
    revision: int
    locks: Locks = Locks()
    lock_result: Result | None = None

    @property
    def loaded(self) -> bool:
        return self.trajectory is not None

    @property
    def level(self) -> Level:
        levels = [c.level for c in self.conditions] + ([self.latch.level] if self.latch else [])
        return max(levels, default=Level.OK)

    @property
    def message(self) -> str:
        """One line: the latched cause, else the worst active condition, else the mode."""
        if self.latch is not None:
            return f"{self.mode.value}: {self.latch.text} (latched: enable to re-arm)"
        worst = max(self.conditions, key=lambda c: c.level, default=None)
        if worst is not None and worst.level > Level.OK:
            return f"{self.mode.value}: {worst.text}"
        return self.mode.value


class LegDriver:
    """The control loop on a python-can bus.

    Args:
        config: validated settings.
        bus: the leg bus; shut down by :meth:`close` only if ``owns_bus``.
        protocol: the DBC protocol (the packaged one if None).
        timing_window: cycles the timing statistics cover.
    """

    def __init__(
        self,
        config: DriverConfig,
        bus: can.BusABC,
        protocol: Protocol | None = None,
        owns_bus: bool = False,
        timing_window: int = 2000,
    ):
        self.config = config
        self.bus = bus
        self.protocol = protocol or packaged_protocol()
        self._owns_bus = owns_bus
        self._status_period = self.protocol.status_period
        self._requests = RequestQueue()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._timer = CycleTimer(config.period, timing_window)
        self._events = EventLog()
        # -- owned by the control thread --
        self._meas = Measurements()
        self._mode = Mode.DISABLED
        self._latch: Condition | None = None
        self._conditions: list[Condition] = []
        self._hold: np.ndarray | None = None
        self._stream = SetpointStream()
        # heartbeat send times
        self._asked: collections.deque[float] = collections.deque(maxlen=STALE_CYCLES)
        self._plan_time = 0.0  # s along the plan: advances at most step_interval_max a cycle
        self._plan_clock = 0.0  # monotonic s of the last advance
        self._plan: Plan | None = None
        self._t0 = 0.0
        self._loaded: tuple[Trajectory, bytes] | None = None  # and its goal id
        self._goals = GoalHistory()
        self._last_rejection = ""
        self._locks = Locks(stamp=time.time())
        self._lock_result: Result | None = None
        self._commands = HostCommands(self._requests, self._status_period)
        self._bus_faults: list[str] = []
        self._notices = Notices(self._events)
        self._tx_failed = False
        self._tx_failed_cycles = 0
        self._tx_error = ""
        self._heartbeat = 0
        self._counters: collections.Counter[str] = collections.Counter()
        self._revision = 0
        self._snapshot = self._make_snapshot()

    # == life cycle ===================================================================

    def start(self) -> "LegDriver":
        """Start the control thread, after two process-wide settings a Python control loop needs:

        - the interpreter's thread switch interval drops to SWITCH_INTERVAL (CPython: 5 ms), so
          no other Python thread of the process (ROS executor, an in-process simulator) keeps
          the GIL from the loop for longer;
        - the heap is collected once and frozen (``gc.freeze``): a full collection holds the
          GIL while it walks every object, tens of ms in a large process, so later ones walk
          only the objects made since.
        """
        if self._thread is not None:
            raise RuntimeError("driver already started")
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))
        gc.collect()
        gc.freeze()
        self._thread = threading.Thread(target=self._run, name="leg-driver-control", daemon=True)
        self._thread.start()
        return self

    @property
    def native_thread_id(self) -> int | None:
        """The control thread's OS thread id (for CPU accounting), None before start."""
        return None if self._thread is None else self._thread.native_id

    def reset_timing(self) -> None:
        """Start the timing statistics afresh (e.g. after a warm-up)."""
        self._timer.reset(self.config.period)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._closing.is_set()

    def close(self, timeout: float = CLOSE_TIMEOUT) -> None:
        """Stop the loop thread and close an owned bus.

        No safe stop: call :meth:`safe_stop` first.
        """
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError(f"control thread did not stop within {timeout} s")
        if self._owns_bus:
            self.bus.shutdown()

    def __enter__(self) -> "LegDriver":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # == public requests (any thread) ==================================================

    def snapshot(self) -> Snapshot:
        return self._snapshot

    def timing(self) -> TimingStats:
        return self._timer.stats()

    @property
    def bus_load(self) -> BusLoad:
        return self.config.bus_load

    def events_since(self, seq: int) -> list[Event]:
        """Log-worthy events (faults, state changes) with a sequence number above ``seq``."""
        return self._events.since(seq)

    def submit(self, joint_names: Sequence[str], points: Sequence[TrajectoryPoint]) -> Result:
        """Validate a trajectory (in the caller's thread) and load it for :meth:`execute`.

        The busy check comes first: a trajectory sent during an execution is rejected at
        once, before any of its points is read (the loop checks again when loading)."""
        if self._snapshot.mode is Mode.EXECUTING:
            busy = self._call(self._h_busy)
            if not busy.ok:
                return busy
        try:
            trajectory = validate(joint_names, points, self.config)
        except TrajectoryError as e:
            return self.reject(f"trajectory rejected: {e}")
        return self._call(self._h_load, trajectory)

    def reject(self, reason: str) -> Result:
        """Record (for the diagnostics) a trajectory rejected for ``reason``.

        Returns the failure.
        """
        self._call(self._h_reject, reason)
        return Result(False, reason)

    def execute(self) -> Result:
        """Start the loaded trajectory from the held setpoint (planned in the caller's thread
        from the snapshot; the loop checks that neither changed meanwhile)."""
        snap = self._snapshot
        if snap.trajectory is None:
            return Result(
                False,
                "no trajectory loaded: publish one first"
                + (f" (last rejected: {snap.last_rejection})" if snap.last_rejection else ""),
            )
        if snap.hold is None:
            return Result(False, f"not enabled (mode {snap.mode.value}): call enable first")
        mismatch = self._start_mismatch(snap.trajectory, snap.positions)
        if mismatch is not None:  # before the curve check, which would blame the speed
            return self.reject(mismatch)
        try:
            plan = Plan(snap.trajectory, snap.hold)
            plan.check(self.config, snap.locks)
        except TrajectoryError as e:
            return self.reject(f"trajectory rejected at execute: {e}")
        return self._call(self._h_execute, plan, snap.hold, snap.locks)

    def lock(self, names: Sequence[str], positions: Sequence[float]) -> Result:
        """Set the locked legs to ``names`` held at ``positions`` (m, one per name or none;
        NaN: where it stands, or its held length if locked already): every leg not named is
        unlocked. All or nothing; not while enabling, executing or stopping
        (``driver.locks.parse_request`` and msg_docs/leg_driver.md give the rules)."""
        return self._call(self._h_lock, list(names), list(positions))

    def stop(self, reason: str = "stopped by request") -> Result:
        """Abort any execution, brake to rest at acceleration_max and hold; latches."""
        return self._call(self._h_stop, reason)

    def stop_request(self, reason: str) -> Result:
        """The stop another node asks for (a contact detector): :meth:`stop` with the reason
        ``stopped: <reason>``, the event logged as a WARN. Refused (counted, logged) for a
        reason that is empty, over STOP_REASON_MAX characters or not one line; ignored
        (counted, logged once while repeated) where ``stop`` changes nothing: disabled,
        quick-stopped, or holding / braking already latched, so repeating it is harmless."""
        return self._call(self._h_stop_request, reason)

    def enable(self, on: bool) -> Result:
        """Enable (waits for all 24 actuators to confirm, up to command_timeout) or disable."""
        fut: concurrent.futures.Future = concurrent.futures.Future()
        return self._call(
            self._h_enable,
            bool(on),
            fut,
            fut=fut,
            timeout=self.config.command_timeout + COMMAND_GRACE,
        )

    def reconfigure(self, config: DriverConfig) -> Result:
        """Apply new settings.

        Not while enabling, executing or stopping; bus settings need a restart.
        """
        return self._call(self._h_reconfigure, config)

    def safe_stop(self, timeout: float = SAFE_STOP_TIMEOUT) -> str:
        """Brake any motion to rest, then disable the actuators (self-locking, they hold).

        Bounded by ``timeout`` s; returns what was done, for the log."""
        deadline = time.monotonic() + timeout
        before = self._snapshot.mode
        if not self.running:
            return (
                "safe stop: the control loop is not running; "
                "the actuators quick-stop on heartbeat loss"
            )
        if before in TRACKING or before is Mode.ENABLING:
            self.stop("driver shutting down")
            while self._snapshot.mode is Mode.STOPPING and time.monotonic() < deadline:
                time.sleep(self.config.period)
        result = self.enable(False)
        while time.monotonic() < deadline:
            snap = self._snapshot
            if np.all(snap.states == ActuatorState.DISABLED):
                return (
                    f"safe stop from {before.value}: at rest, "
                    "actuators disabled (they hold unpowered)"
                )
            time.sleep(self.config.period)
        return (
            f"safe stop from {before.value}: {result.message}; "
            "not every actuator confirmed DISABLED "
            f"within {timeout} s (they quick-stop on heartbeat loss)"
        )

    def _call(
        self, fn, *args, fut: concurrent.futures.Future | None = None, timeout: float | None = None
    ) -> Result:
        """``fn(now, *args)`` on the control thread; its Result."""
        if not self.running:
            return Result(False, "the driver's control loop is not running")
        return self._requests.call(
            fn,
            args,
            timeout or REQUEST_CYCLES * self.config.period + REQUEST_MARGIN,
            self.config.command_timeout + COMMAND_GRACE,
            fut,
        )

    # == the loop ======================================================================

    def _set_priority(self) -> None:
        priority = self.config.thread_priority
        if priority == 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread
        except (OSError, AttributeError) as e:
            self._events.append(
                Level.WARN,
                f"could not run the control thread at SCHED_FIFO priority {priority} "
                f"({e}): normal scheduling, expect more jitter",
            )
            self._counters["realtime"] = 0
        else:
            self._counters["realtime"] = priority

    def _run(self) -> None:
        self._set_priority()
        deadline = time.monotonic()
        while not self._closing.is_set():
            self._receive_until(deadline)
            now = time.monotonic()
            self._timer.started(now)
            try:
                self._cycle(now)
            except Exception as e:  # the loop must survive anything: report, hold, go on
                log.exception("control cycle failed")
                self._internal_error(e)
            self._timer.finished(time.monotonic())
            deadline += self.config.period
            late = time.monotonic() - deadline
            if late > self.config.period:  # skip the missed cycles rather than bunching them
                skipped = int(late // self.config.period)
                deadline += skipped * self.config.period
                self._timer.overran(skipped)
                self._counters["stalls"] += 1
                self._notices.post(
                    "stall",
                    f"the control loop stalled {1e3 * late:.0f} ms ({skipped} cycles "
                    f"skipped): a motion is delayed, never skipped ahead",
                )
        self._commands.answer_enable(Result(False, "the driver closed"))
        self._requests.close("the driver closed")

    def _receive_until(self, deadline: float) -> None:
        """Handle frames until ``deadline``, then whatever is already queued (bounded): a
        cycle that starts late must judge the measurements by what has arrived, not call
        feedback stale that sits unread in the receive queue."""
        drained = 0
        while drained < DRAIN_LIMIT:
            remaining = deadline - time.monotonic()
            try:
                msg = self.bus.recv(timeout=max(remaining, 0.0))
            except can.CanError as e:
                self._notices.post("receive", f"CAN receive failed: {e}")
                self._bus_faults.append(f"receive failed: {e}")
                self._closing.wait(max(deadline - time.monotonic(), 0.0))
                return
            if msg is not None:
                self._on_frame(msg, time.monotonic())
            if remaining <= 0:
                if msg is None:
                    return
                drained += 1

    def _on_frame(self, msg: can.Message, now: float) -> None:
        self._counters["rx_frames"] += 1
        try:
            frame = self.protocol.decode(msg)
        except ProtocolError as e:
            self._counters["rx_malformed"] += 1
            self._notices.post("malformed", f"malformed frame ignored: {e}")
            return
        if isinstance(frame, ErrorFrame):
            if frame.fatal:
                self._counters["error_frames_fatal"] += 1
                self._bus_faults.append(frame.description)
            else:
                self._counters["error_frames"] += 1
                self._notices.post("controller", f"CAN controller reports: {frame.description}")
        elif isinstance(frame, (FeedbackFrame, LoadCellFrame, StatusFrame)):
            self._meas.update(frame, now)
        else:  # a host frame we did not send: another host drives the legs
            self._counters["rx_foreign_host"] += 1
            self._notices.post(
                "foreign",
                f"another host transmits on the leg bus ({type(frame).__name__} "
                f"0x{msg.arbitration_id:x}): the actuators may follow it",
                Level.ERROR,
            )

    def _cycle(self, now: float) -> None:
        self._requests.serve(now)
        execution = None
        if self._mode is Mode.EXECUTING:
            assert self._plan is not None  # EXECUTING is entered with a plan, left without
            execution = Execution(now - self._t0, self._plan.duration, self._stream.recent())
        asked = self._asked[0] if len(self._asked) == STALE_CYCLES else -np.inf
        self._conditions = monitor(
            self._meas,
            now,
            self.config,
            self._status_period,
            self._mode,
            self._bus_faults,
            self._tx_failed_cycles,
            self._tx_error,
            execution,
            asked,
            self._locks,
        )
        self._bus_faults = []
        self._notices.report(now, self._conditions)
        self._react(now)
        target = self._setpoints(now)
        if target is not None:
            self._send_setpoints(*target, now)
        command = self._commands.to_send(self._meas, now)
        if command is not None:
            self._send(self.protocol.command(command))
        self._heartbeat = (self._heartbeat + 1) % HEARTBEAT_WRAP
        self._send(self.protocol.heartbeat(self._heartbeat))
        self._asked.append(time.monotonic())
        self._tx_failed_cycles = self._tx_failed_cycles + 1 if self._tx_failed else 0
        self._tx_failed = False
        self._snapshot = self._make_snapshot()
        self._requests.deliver()  # after the snapshot, so a caller sees what it was told

    # -- safety reactions --

    def _react(self, now: float) -> None:
        for c in self._conditions:
            if c.action is Action.QUICK_STOP and self._mode in TRACKING + (Mode.ENABLING,):
                self._quick_stop(c)
            elif c.action is Action.HOLD and self._mode in TRACKING + (Mode.ENABLING,):
                self._fault(c)

    def _latch_on(self, c: Condition) -> None:
        if self._latch is None or c.level > self._latch.level:
            self._latch = c
            self._changed()
            self._events.append(c.level, c.text)

    def _fault(self, c: Condition) -> None:
        """Abort, brake to rest and hold (or give up enabling), and latch ``c``."""
        if self._mode is Mode.EXECUTING:
            self._finish_goal(GoalState.ABORTED, c.text)
            self._set_mode(Mode.STOPPING)
        elif self._mode is Mode.ENABLING:
            self._fail_enable(c.text)
        self._latch_on(c)

    def _quick_stop(self, c: Condition) -> None:
        if self._mode is Mode.EXECUTING:
            self._finish_goal(GoalState.ABORTED, c.text)
        elif self._mode is Mode.ENABLING:
            self._abandon_enable(c.text)
        self._set_mode(Mode.QUICK_STOPPED)
        self._commands.issue(Command.QUICK_STOP)
        self._hold = None
        self._latch_on(c)

    def _internal_error(self, e: Exception) -> None:
        try:
            self._fault(
                Condition(Level.ERROR, Action.HOLD, f"internal error in the control loop: {e!r}")
            )
        except Exception:  # noqa: BLE001 - already failing; the log has the first traceback
            log.exception("could not hold after an internal error")

    # -- setpoints --

    def _setpoints(self, now: float) -> tuple[np.ndarray, np.ndarray] | None:
        """This cycle's (setpoints, velocities) by mode, or None to send none."""
        zero = np.zeros(NUM_LEGS)
        if self._mode is Mode.ENABLING:
            self._progress_enable(now)
            return (self._hold, zero) if self._hold is not None else None
        if self._mode is Mode.HOLD:
            assert self._hold is not None  # every way into HOLD sets it, only leaving clears it
            return self._hold, zero
        if self._mode is Mode.EXECUTING:
            plan = self._plan
            assert plan is not None  # EXECUTING is entered with a plan, left without
            # a late cycle delays the plan instead of jumping along it: the setpoint step stays
            # within what the guard allows however long the host stalled
            self._plan_time += min(now - self._plan_clock, self.config.step_interval_max)
            self._plan_clock = now
            p, v = plan.sample(self._plan_time)
            if self._plan_time >= plan.duration:
                # a locked leg does not track: the monitor holds it to its held length
                error = np.where(self._locks.mask, 0.0, np.abs(self._meas.positions - plan.final))
                if np.all(error <= self.config.goal_tolerance):
                    self._hold = plan.final.copy()
                    self._finish_goal(
                        GoalState.SUCCEEDED,
                        f"reached the goal within "
                        f"{1e3 * float(np.max(error)):.3f} mm in {now - self._t0:.2f} s",
                    )
                    self._set_mode(Mode.HOLD)
                    return self._hold, zero
            return p, v
        if self._mode is Mode.STOPPING:
            p, v = self._stream.brake(now, self.config)
            if not np.any(v):
                self._hold = p
                self._set_mode(Mode.HOLD)
            return p, v
        return None

    def _send_setpoints(self, p: np.ndarray, v: np.ndarray, now: float) -> None:
        reason = self._stream.violation(p, now, self.config)
        if reason is not None:
            self._fault(
                Condition(Level.ERROR, Action.HOLD, f"setpoint guard refused to send: {reason}")
            )
            if self._stream.last is None:
                return
            p, v = self._stream.last, np.zeros(NUM_LEGS)  # hold what was last sent, which passed
            self._hold = p
            if self._mode is Mode.STOPPING:
                self._set_mode(Mode.HOLD)
        self._stream.sent(p, v, now)
        for msg in self.protocol.setpoints(p):
            self._send(msg)

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=0)
            self._counters["tx_frames"] += 1
        except can.CanError as e:  # SocketCAN: ENOBUFS when the transmit queue is full
            self._counters["tx_failed"] += 1
            self._tx_failed = True
            self._tx_error = str(e)

    # -- enabling --

    def _progress_enable(self, now: float) -> None:
        outcome = self._commands.enable_outcome(
            self._meas, now, self.config.command_timeout, self._locks.mask
        )
        if outcome is None:
            return
        if not outcome.ok:
            self._fail_enable(outcome.message)
            return
        self._latch = None
        self._set_mode(Mode.HOLD)
        self._events.append(Level.OK, "enabled: holding the measured lengths")
        self._commands.answer_enable(outcome)

    def _fail_enable(self, reason: str) -> None:
        self._set_mode(Mode.DISABLED)
        self._commands.issue(Command.DISABLE)
        self._hold = None
        self._abandon_enable(reason)

    def _abandon_enable(self, reason: str) -> None:
        """Latch ``reason`` and answer the enable request with it (the caller picks the mode)."""
        self._latch_on(Condition(Level.ERROR, Action.NONE, reason))
        self._commands.answer_enable(Result(False, reason))

    # -- request handlers (control thread; ``now`` first) --

    def _h_reject(self, now: float, reason: str) -> Result:
        self._last_rejection = reason
        self._changed()
        self._events.append(Level.WARN, reason)
        return Result(False, reason)

    def _start_mismatch(self, trajectory: Trajectory, measured: np.ndarray) -> str | None:
        """Why ``trajectory`` cannot start from the ``measured`` (24,) m lengths, or None."""
        error = np.abs(trajectory.positions[0] - measured)
        k = int(np.nanargmax(error)) if np.any(np.isfinite(error)) else 0
        if not error[k] <= self.config.start_tolerance:
            return (
                f"trajectory rejected at execute: its start is {1e3 * error[k]:.3f} mm "
                f"from the measured length of {names_of([k])} "
                f"(start_tolerance {1e3 * self.config.start_tolerance:g} mm): "
                "it was planned from another pose than the robot's; "
                "plan again from the measured one"
            )
        return None

    def _h_busy(self, now: float) -> Result:
        """The busy rejection of a trajectory sent during an execution (Result ok if none runs)."""
        if self._mode is not Mode.EXECUTING:
            return Result(True, "not executing")
        assert self._plan is not None  # EXECUTING is entered with a plan, left without
        left = self._plan.duration - self._plan_time
        return self._h_reject(
            now,
            f"trajectory rejected: busy executing another ({max(left, 0):.2f} s "
            f"left); stop it first or wait (one trajectory at a time)",
        )

    def _h_load(self, now: float, trajectory: Trajectory) -> Result:
        busy = self._h_busy(now)
        if not busy.ok:
            return busy
        locked = trajectory_violation(
            trajectory.positions, self._locks, self.config.goal_tolerance, lambda k: f"point {k}"
        )
        if locked is not None:
            return self._h_reject(now, f"trajectory rejected: {locked}")
        if self._loaded is not None:
            self._goal_changed(
                self._goals.set(
                    self._loaded[1],
                    GoalState.CANCELED,
                    "replaced by a newer trajectory before execute",
                )
            )
        goal_id = uuid.uuid4().bytes
        n, duration = len(trajectory.times), trajectory.duration
        self._loaded = (trajectory, goal_id)
        self._last_rejection = ""
        self._goal_changed(
            self._goals.set(
                goal_id, GoalState.ACCEPTED, f"{n} points, {duration:.3f} s: waiting for execute"
            )
        )
        return Result(
            True, f"trajectory accepted: {n} points, {duration:.3f} s; call execute to start it"
        )

    def _h_execute(self, now: float, plan: Plan, start: np.ndarray, locks: Locks) -> Result:
        if self._loaded is None or self._loaded[0] is not plan.trajectory:
            return Result(False, "the loaded trajectory changed meanwhile: execute again")
        if locks is not self._locks:
            return Result(False, "the locked legs changed meanwhile: execute again")
        if self._mode is not Mode.HOLD:
            return Result(
                False,
                f"cannot execute in mode {self._mode.value}"
                + (
                    ": call enable first"
                    if self._mode is not Mode.EXECUTING
                    else ": one trajectory at a time"
                ),
            )
        if self._latch is not None:
            return Result(False, f"latched after '{self._latch.text}': call enable to re-arm")
        if self._hold is None or not np.array_equal(self._hold, start):
            return Result(False, "the held setpoint changed meanwhile: execute again")
        blocking = [c.text for c in self._conditions if c.action is not Action.NONE]
        if blocking:
            return Result(False, "unsafe to start: " + "; ".join(blocking))
        mismatch = self._start_mismatch(plan.trajectory, self._meas.positions)
        if mismatch is not None:
            return self._h_reject(now, mismatch)
        self._plan, self._t0, self._plan_time, self._plan_clock = plan, now, 0.0, now
        goal_id, self._loaded = self._loaded[1], None  # a trajectory runs once
        self._goal_changed(self._goals.start(goal_id, f"executing {plan.duration:.3f} s"))
        self._set_mode(Mode.EXECUTING)
        return Result(
            True, f"executing {len(plan.trajectory.times)} points over {plan.duration:.3f} s"
        )

    def _h_stop(self, now: float, reason: str) -> Result:
        mode = self._mode
        if mode is Mode.EXECUTING:
            self._finish_goal(GoalState.CANCELED, reason)
            self._set_mode(Mode.STOPPING)
        elif mode is Mode.ENABLING:
            self._fail_enable(f"enable interrupted: {reason}")
            return Result(True, f"{reason}: enable interrupted, disabling")
        elif mode is Mode.DISABLED:
            return Result(True, "disabled: nothing moves")
        elif mode is Mode.QUICK_STOPPED:
            return Result(True, "quick-stopped: the actuators hold")
        self._latch_on(Condition(Level.OK, Action.NONE, reason))
        speed = float(np.max(np.abs(self._stream.velocities)))
        return Result(
            True,
            f"{reason}: braking from {speed:.4f} m/s at {self.config.acceleration_max} m/s^2, "
            f"then holding; enable to re-arm",
        )

    def _h_stop_request(self, now: float, reason: str) -> Result:
        refusal = stop_request_refusal(reason)
        if refusal is not None:
            self._counters["stop_requests_refused"] += 1
            self._notices.post(f"stop request: {refusal}", refusal)  # each kind logged once
            return Result(False, refusal)
        needless = self._stop_needless()
        if needless is not None:
            # a detector repeats its request while the cause lasts: one log line, not one each
            self._counters["stop_requests_ignored"] += 1
            text = f"stop request ignored ({needless}): {reason}"
            self._notices.post("stop_request_ignored", text, Level.OK)
            return Result(True, text)
        self._counters["stop_requests"] += 1
        result = self._h_stop(now, f"stopped: {reason}")
        self._events.append(Level.WARN, f"stop request: {result.message}")
        return result

    def _stop_needless(self) -> str | None:
        """Why a stop would change nothing now (what ``_h_stop`` leaves as it is), or None."""
        if self._mode is Mode.DISABLED:
            return "disabled: nothing moves"
        if self._mode is Mode.QUICK_STOPPED:
            return "quick-stopped: the actuators hold"
        if self._mode in (Mode.HOLD, Mode.STOPPING) and self._latch is not None:
            return f"{self._mode.value}, latched after '{self._latch.text}'"
        return None

    def _h_enable(self, now: float, on: bool, fut: concurrent.futures.Future):
        if not on:
            if self._mode is Mode.EXECUTING:
                self._finish_goal(GoalState.ABORTED, "disabled during execution")
            if self._mode is Mode.ENABLING:
                self._commands.answer_enable(Result(False, "disabled while enabling"))
            self._set_mode(Mode.DISABLED)
            self._commands.issue(Command.DISABLE)
            self._hold = None
            return Result(True, "disabling: the actuators stop and hold unpowered")
        if self._mode in (Mode.EXECUTING, Mode.ENABLING):
            return Result(False, f"cannot enable while {self._mode.value}")
        blocking = [
            c.text for c in self._conditions if c.level is Level.ERROR and not c.cleared_by_enable
        ]
        if blocking:
            return Result(False, "cannot enable: " + "; ".join(blocking))
        hold = self._meas.positions.copy()
        hold[list(self._locks.legs)] = self._locks.lengths  # within goal_tolerance, or refused
        reason = setpoint_violation(hold, None, 0.0, self.config)
        if reason is not None:
            return Result(False, f"cannot enable: cannot hold the measured lengths: {reason}")
        self._hold = hold
        self._stream.restart()  # holding where the legs are is never a jump
        self._commands.enable(fut)
        self._set_mode(Mode.ENABLING)
        return PENDING

    def _h_lock(self, now: float, names: list[str], positions: list[float]) -> Result:
        result = self._lock(names, positions)
        self._lock_result = result
        self._changed()
        self._events.append(Level.OK if result.ok else Level.WARN, result.message)
        return result

    def _lock(self, names: list[str], positions: list[float]) -> Result:
        """The answer to a lock request; the new set applied when it is ok."""
        refused = "lock request refused: "
        if self._mode in (Mode.ENABLING, Mode.EXECUTING, Mode.STOPPING):
            return Result(
                False,
                f"{refused}cannot change the locked legs while {self._mode.value}: "
                "stop or wait until the driver holds",
            )
        try:
            held = parse_request(names, positions, self._meas.positions, self._locks, self.config)
        except LockError as e:
            return Result(False, f"{refused}{e}")
        freed = [k for k in self._locks.legs if k not in held]
        for k in freed:
            setpoint = (
                None if self._mode is not Mode.HOLD or self._hold is None else float(self._hold[k])
            )
            reason = unlock_refusal(
                k, int(self._meas.states[k]), float(self._meas.positions[k]), setpoint, self.config
            )
            if reason is not None:
                return Result(False, f"{refused}{reason}")
        old = self._locks.as_dict()
        if held != old:  # the same set stays the same object: an execute in flight goes on
            self._locks = Locks.of(held)
        parts = [f"locked {names_of([k])} at {v:.6f} m" for k, v in held.items() if k not in old]
        parts += [
            f"held {names_of([k])} at {v:.6f} m (was {old[k]:.6f} m)"
            for k, v in held.items()
            if k in old and v != old[k]
        ]
        parts += [f"unlocked {names_of(freed)}"] * bool(freed)
        what = "; ".join(parts) or "no change"
        return Result(
            True,
            f"locked legs: {what}; now {len(self._locks)} locked"
            + (f": {self._locks.describe()}" if self._locks else " (normal mode)"),
        )

    def _h_reconfigure(self, now: float, config: DriverConfig) -> Result:
        if self._mode in (Mode.ENABLING, Mode.EXECUTING, Mode.STOPPING):
            return Result(False, f"cannot change parameters while {self._mode.value}")
        fixed = [
            n
            for n in ("interface", "channel", "bitrate", "thread_priority")
            if getattr(config, n) != getattr(self.config, n)
        ]
        if fixed:
            return Result(False, f"{fixed[0]} cannot change while running: restart the driver")
        if config.period != self.config.period:
            self._timer.reset(config.period)
        self.config = config
        self._changed()
        return Result(True, "parameters applied")

    # -- bookkeeping --

    def _set_mode(self, mode: Mode) -> None:
        if mode is not self._mode:
            if mode not in TRANSITIONS[self._mode]:
                raise RuntimeError(f"illegal mode transition {self._mode.value} -> {mode.value}")
            self._mode = mode
            self._changed()

    def _finish_goal(self, state: GoalState, text: str) -> None:
        """End the executing goal, if any, and its plan."""
        goal = self._goals.finish(state, text)
        if goal is not None:
            self._goal_changed(goal)
        self._plan = None

    def _goal_changed(self, goal: Goal) -> None:
        self._changed()
        self._events.append(
            Level.ERROR if goal.state is GoalState.ABORTED else Level.OK,
            f"trajectory {uuid.UUID(bytes=goal.goal_id)}: {goal.state.name.lower()}: {goal.text}",
        )

    def _changed(self) -> None:
        self._revision += 1

    def _make_snapshot(self) -> Snapshot:
        m, stream = self._meas, self._stream
        return Snapshot(
            mode=self._mode,
            latch=self._latch,
            conditions=tuple(self._conditions),
            positions=m.positions.copy(),
            velocities=m.velocities.copy(),
            forces=m.forces.copy(),
            states=m.states.copy(),
            feedback_stamp=float(min(np.min(m.stamps["feedback"]), np.min(m.stamps["load_cell"]))),
            setpoints=None if stream.last is None else stream.last.copy(),
            setpoint_velocities=None if stream.last is None else stream.velocities.copy(),
            setpoint_stamp=stream.stamp,
            hold=None if self._hold is None else self._hold.copy(),
            goals=self._goals.goals,
            trajectory=None if self._loaded is None else self._loaded[0],
            last_rejection=self._last_rejection,
            counters=dict(self._counters),
            revision=self._revision,
            locks=self._locks,
            lock_result=self._lock_result,
        )
