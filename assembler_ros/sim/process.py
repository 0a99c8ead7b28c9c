"""The simulator in a process of its own.

:class:`SimProcess` is a proxy of ``sim.simulator.Simulator``.

In one process with the driver, the simulator's device thread shares the driver's GIL: a gc
pass, the ROS executor or any busy thread there delays its answers past the driver's 30 ms
staleness limit now and then. In its own process (on a bus both reach: the ``ipc`` bus of
``sim.ipc_bus``) its timing depends on its own small process only, as real devices answer
on their own CPU.

``SimProcess(channel, assembler, config)`` starts ``python -m assembler_ros.sim.process FD``
(subprocess, not multiprocessing: the parent may be a ROS node, whose main module a spawned
child would import again) and returns once the simulator runs, or raises the child's own
startup error. The child holds the other end of a SOCK_SEQPACKET control connection: one
pickled ``(method, args)`` request per packet, one ``("ok", value)`` or ``("error", exc)``
reply. Its life is tied to that connection: at EOF (the parent closed it, or died, even by
SIGKILL: the kernel closes its end) the child stops the simulator and exits. Not
PR_SET_PDEATHSIG, which fires when the parent *thread* that started the child ends. The
child ignores SIGINT: a terminal's Ctrl-C reaches the whole process group, and the parent's
safe stop still needs the simulated actuators to answer.

The child runs at SCHED_FIFO (``SimConfig.thread_priority`` for the device thread, as in
process; CONTROL_PRIORITY_DROP below it for the thread serving the proxy, so that thread
neither preempts the device thread nor, preempted while holding the GIL, stalls it behind
a busy process), warning on stderr and carrying on at normal scheduling if refused.
"""

from __future__ import annotations

import gc
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading

from assembler_ros.can.protocol import Fault
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.sim.simulator import SimConfig, SimStats, Simulator

IPC_INTERFACE = "ipc"  # sim.ipc_bus, registered with python-can in setup.py
# s for the child to import, build and start the simulator on a loaded machine
START_TIMEOUT = 60.0
CALL_TIMEOUT = 5.0  # s for one forwarded call
CLOSE_TIMEOUT = 5.0  # s for the child to stop before it is killed
MESSAGE_MAX = 1 << 16  # bytes of one pickled request or reply
CONTROL_PRIORITY_DROP = 10  # the serving thread's SCHED_FIFO priority below the device thread's
FORWARDED = frozenset(
    {
        "positions",
        "states",
        "true_forces",
        "stats",
        "sim_time",
        "stuck",
        "silence_feedback",
        "silence_load_cells",
        "stick",
        "spike_load_cell",
        "freeze_load_cells",
        "kill_load_cells",
        "drift_load_cells",
        "apply_external_force",
        "fault_actuator",
        "set_drop_rate",
        "inject_error_frame",
    }
)


class SimProcessError(ChildProcessError):
    """The simulator process died, did not answer in time, or could not be started (an
    OSError, so a node's start-up handling reports it in one line)."""


class SimProcess:
    """The simulator in a child process on ``interface:channel``; its observation and fault
    injection forwarded (the arguments and results of :class:`Simulator`'s methods: legs
    are flat indices 0..23, positions (24,) m, forces (24,) N).

    Args:
        channel: the bus channel the driver uses.
        assembler: robot description (sent to the child).
        config: simulator settings.
        interface: a python-can interface that reaches across processes (default ``ipc``).
        start_timeout: s for the child to start the simulator.
    """

    def __init__(
        self,
        channel: str,
        assembler: AssemblerConfig,
        config: SimConfig = SimConfig(),
        interface: str = IPC_INTERFACE,
        start_timeout: float = START_TIMEOUT,
    ):
        self._lock = threading.Lock()
        self._closed = False
        self._conn, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", __name__, str(child.fileno())],
                pass_fds=(child.fileno(),),
                stdin=subprocess.DEVNULL,
            )
        except BaseException:
            self._conn.close()
            raise
        finally:
            child.close()
        try:
            self._request(("start", interface, channel, assembler, config), start_timeout)
        except BaseException:
            self._stop()
            raise

    @property
    def pid(self) -> int:
        return self._process.pid

    # -- observation --

    def positions(self):
        """(24,) m, true actuator lengths now."""
        return self._call("positions")

    def states(self):
        """((24,) ActuatorState values, (24,) Fault values)."""
        return self._call("states")

    def true_forces(self):
        """(24,) N, noise-free statics at the current (wire-rounded) lengths."""
        return self._call("true_forces")

    def stats(self) -> SimStats:
        return self._call("stats")

    def sim_time(self) -> float:
        """s since the simulator started (the clock of ``SimConfig.stuck_schedule``)."""
        return self._call("sim_time")

    def stuck(self):
        """((24,) bool stuck, (24,) Fault values a stuck actuator reports)."""
        return self._call("stuck")

    # -- fault injection (Simulator's docstrings say what each does) --

    def silence_feedback(self, legs, silenced: bool = True) -> None:
        self._call("silence_feedback", list(legs), silenced)

    def silence_load_cells(self, legs, silenced: bool = True) -> None:
        self._call("silence_load_cells", list(legs), silenced)

    def stick(self, legs, stuck: bool = True, fault: Fault | None = None) -> None:
        self._call("stick", list(legs), stuck, None if fault is None else Fault(fault))

    def spike_load_cell(self, legs, force: float) -> None:
        self._call("spike_load_cell", list(legs), force)

    def freeze_load_cells(self, legs, frozen: bool = True) -> None:
        self._call("freeze_load_cells", list(legs), frozen)

    def kill_load_cells(self, legs, dead: bool = True) -> None:
        self._call("kill_load_cells", list(legs), dead)

    def drift_load_cells(self, legs, rate: float) -> None:
        self._call("drift_load_cells", list(legs), rate)

    def apply_external_force(self, plate: int, force, point=(0.0, 0.0, 0.0)) -> None:
        self._call("apply_external_force", plate, force, point)

    def fault_actuator(self, legs, fault: Fault) -> None:
        self._call("fault_actuator", list(legs), Fault(fault))

    def set_drop_rate(self, rate: float) -> None:
        self._call("set_drop_rate", rate)

    def inject_error_frame(self, error_class: int, controller: int = 0) -> None:
        self._call("inject_error_frame", error_class, controller)

    # -- life cycle --

    def close(self) -> None:
        """Stop the simulator and reap the child (bounded: killed after CLOSE_TIMEOUT s).
        SimProcessError if it had died or did not stop cleanly."""
        if self._closed:
            return
        self._closed = True
        with self._lock:
            try:
                self._conn.send(_packet(("close",)))
            except OSError:
                pass  # already gone: the exit status says how
            self._stop()
        if self._process.returncode != 0:
            raise SimProcessError(
                f"simulator process {self.pid} ended with status {self._process.returncode}"
            )

    def __enter__(self) -> "SimProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _stop(self) -> None:
        """Close the control connection (EOF: the child stops) and reap the child, bounded."""
        self._conn.close()
        try:
            self._process.wait(CLOSE_TIMEOUT)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()

    # -- forwarding --

    def _call(self, method: str, *args):
        return self._request((method, *args), CALL_TIMEOUT)

    def _request(self, request: tuple, timeout: float):
        """Send one request and return the child's answer; raise its exception, or
        SimProcessError if it is gone or silent for ``timeout`` s."""
        with self._lock:
            try:
                self._conn.settimeout(timeout)
                self._conn.send(_packet(request))
                reply = self._conn.recv(MESSAGE_MAX)
            except TimeoutError:  # a late answer would pass for the next one's: give the child up
                self._conn.close()
                raise SimProcessError(
                    f"simulator process {self.pid} did not answer {request[0]} within "
                    f"{timeout:g} s"
                ) from None
            except OSError:  # closed, or ECONNRESET
                reply = b""
        if not reply:
            raise SimProcessError(f"simulator process {self.pid} is gone ({self._exit_status()})")
        status, value = pickle.loads(reply)
        if status == "error":
            value.add_note(f"(raised in simulator process {self.pid})")
            raise value
        return value

    def _exit_status(self) -> str:
        try:
            return f"exit status {self._process.wait(1.0)}"
        except subprocess.TimeoutExpired:
            return "still running, its control connection closed"


def _packet(message: tuple) -> bytes:
    data = pickle.dumps(message)
    if len(data) > MESSAGE_MAX:
        raise ValueError(
            f"simulator process: a {message[0]} message of {len(data)} bytes exceeds {MESSAGE_MAX}"
        )
    return data


# == the child ========================================================================


def _realtime(priority: int) -> None:
    """This (serving) thread at SCHED_FIFO CONTROL_PRIORITY_DROP below ``priority``.

    A WARN on refusal.
    """
    if priority == 0:
        return
    try:
        os.sched_setscheduler(
            0, os.SCHED_FIFO, os.sched_param(max(1, priority - CONTROL_PRIORITY_DROP))
        )
    except OSError as e:
        print(
            f"assembler sim process: SCHED_FIFO refused ({e}): normal scheduling, "
            "its frames may come late on a busy machine",
            file=sys.stderr,
            flush=True,
        )


def _start(
    interface: str, channel: str, assembler: AssemblerConfig, config: SimConfig
) -> Simulator:
    _realtime(config.thread_priority)
    sim = Simulator.open(interface, channel, assembler, config)
    gc.collect()  # the imports' heap frozen: later collections walk only what the simulator makes
    gc.freeze()
    return sim.start()


def _reply(conn: socket.socket, status: str, value) -> None:
    try:
        data = _packet((status, value))
    except (pickle.PicklingError, TypeError, AttributeError, ValueError) as e:
        data = _packet(
            ("error", SimProcessError(f"{type(value).__name__}: {value} (reply not sent: {e})"))
        )
    conn.send(data)


def serve(conn: socket.socket) -> int:
    """The child's main loop: start the simulator, answer requests until "close" or EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    packet = conn.recv(MESSAGE_MAX)
    if not packet:  # the parent went before asking
        return 0
    try:
        sim = _start(*pickle.loads(packet)[1:])
    except Exception as e:  # the parent raises it with this message
        _reply(conn, "error", e)
        return 1
    _reply(conn, "ok", os.getpid())
    try:
        while (packet := conn.recv(MESSAGE_MAX)) and (request := pickle.loads(packet))[
            0
        ] != "close":
            method, *args = request
            try:
                if method not in FORWARDED:
                    raise ValueError(
                        f"simulator process: no method {method!r} (forwarded: {sorted(FORWARDED)})"
                    )
                _reply(conn, "ok", getattr(sim, method)(*args))
            except Exception as e:
                _reply(conn, "error", e)
    except OSError:  # ECONNRESET: the parent died
        pass
    finally:
        sim.close()
    return 0


if (
    __name__ == "__main__"
):  # the child: the imported module's serve, so what it pickles names this module
    from assembler_ros.sim.process import serve as _serve

    sys.exit(_serve(socket.socket(fileno=int(sys.argv[1]))))
