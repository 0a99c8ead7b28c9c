"""The simulated leg bus: 24 actuators and load cells answering the driver over CAN.

One thread owns the device side. It integrates the actuators lazily up to each event,
and on every HostHeartbeat (the sampling sync) sends the 8 ActuatorFeedback and 8 LoadCell
frames; it sends the 3 ActuatorStatus frames every status period (the DBC's cycle time)
and at once on any change. Without a heartbeat for ``heartbeat_timeout`` the enabled
actuators quick-stop, as real ones do when the host dies.

Fault injection (thread-safe methods, also reachable as node parameters in
``nodes.sim``): silence a leg's feedback or load-cell frame, stick an actuator (holding its
length, optionally reporting FAULT) on command or at a given sim time (``SimConfig.
stuck_schedule``; sim time is s since :meth:`Simulator.start`), spike, freeze, kill or
drift a load cell, push a plate with an external force, latch an actuator fault, drop
frames at a rate (both directions), and inject a controller error frame such as bus-off.
The load cells weigh the payload the simulated robot really carries (``SimConfig.
payload_mass`` / ``payload_point``; the description's by default).
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time

import can
import numpy as np

from assembler_ros.can.legs import NUM_LEGS
from assembler_ros.can.protocol import (
    GROUP_LEGS,
    CommandFrame,
    Fault,
    HeartbeatFrame,
    Protocol,
    ProtocolError,
    SetpointFrame,
    error_frame,
    load_protocol,
)
from assembler_ros.core.checks import finite_array, is_finite_number
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.kinematics import leg_lengths
from assembler_ros.sim.actuators import ActuatorBank, ActuatorLimits
from assembler_ros.sim.load_cells import LoadCellError, LoadCells

IDLE_WAKE = 0.02  # s, longest sleep of the device thread with nothing to do
CLOSE_TIMEOUT = 2.0  # s for the device thread to finish its step and exit


#: The fault a jam may report, by its name in parameters and docs ("" and "none": no fault).
FAULT_NAMES: dict[str, Fault | None] = {"": None, "none": None} | {
    f.name.lower(): f for f in Fault if f is not Fault.NONE
}


def fault_named(name: str) -> Fault | None:
    """The Fault of a FAULT_NAMES name (None: no fault); ValueError naming the choices."""
    try:
        return FAULT_NAMES[name]
    except KeyError:
        raise ValueError(
            f"unknown fault {name!r}: expected one of {', '.join(repr(n) for n in FAULT_NAMES)}"
        ) from None


@dataclasses.dataclass(frozen=True)
class StuckLeg:
    """A scheduled jam: flat leg index ``leg`` (0..23) sticks ``at`` s of sim time (since
    :meth:`Simulator.start`), reporting FAULT with ``fault`` (None: no fault, it does not
    notice)."""

    leg: int
    at: float
    fault: Fault | None = None

    def __post_init__(self) -> None:
        if isinstance(self.leg, bool) or not isinstance(self.leg, (int, np.integer)):
            raise ValueError(
                f"stuck leg: expected a leg index 0..{NUM_LEGS - 1}, got {self.leg!r}"
            )
        if not 0 <= self.leg < NUM_LEGS:
            raise ValueError(f"stuck leg {self.leg} is not a leg index 0..{NUM_LEGS - 1}")
        if not (is_finite_number(self.at) and self.at >= 0):
            raise ValueError(f"stuck leg {self.leg}: at must be finite and >= 0 s, got {self.at}")
        if self.fault is not None:
            Fault(self.fault)  # ValueError for an unknown code


@dataclasses.dataclass(frozen=True, eq=False)
class SimConfig:
    """Simulator settings (SI).

    velocity_max, acceleration_max: the actuators' own limits (m/s, m/s^2), at least the
    driver's so they can follow its setpoints. force_noise_std: N; force_offsets: (24,) N
    or None for zeros. heartbeat_timeout: s. initial_lengths: (24,) m, or None for the rest
    pose. seed: the noise and drop generator's seed. thread_priority: SCHED_FIFO priority
    of the device thread (0 = normal scheduling): hardware answers on time, and in one
    process with the driver a preempted device thread would hold the GIL for both.
    stuck_schedule: scheduled jams (:class:`StuckLeg`), applied in time order.
    payload_mass (kg, finite, >= 0), payload_point ((3,) m, end-effector frame): the
    payload the simulated robot really carries, which the load cells weigh; None: the
    description's (a payload the planner and the state node do not know is such a setting).
    """

    velocity_max: float = 0.03
    acceleration_max: float = 0.5
    force_noise_std: float = 0.2
    force_offsets: np.ndarray | None = None
    heartbeat_timeout: float = 0.1
    initial_lengths: np.ndarray | None = None
    seed: int = 0
    thread_priority: int = 40
    stuck_schedule: tuple[StuckLeg, ...] = ()
    payload_mass: float | None = None
    payload_point: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not all(isinstance(s, StuckLeg) for s in self.stuck_schedule):
            raise ValueError("stuck_schedule: expected StuckLeg entries")
        if not (is_finite_number(self.heartbeat_timeout) and self.heartbeat_timeout > 0):
            raise ValueError(
                f"heartbeat_timeout must be finite and > 0, got {self.heartbeat_timeout}"
            )
        if self.payload_mass is not None and not (
            is_finite_number(self.payload_mass) and self.payload_mass >= 0
        ):
            raise ValueError(
                f"payload_mass must be finite and >= 0 kg (or None), got {self.payload_mass!r}"
            )
        if self.payload_point is not None:
            point = finite_array(self.payload_point, (3,))
            if point is None:
                raise ValueError(
                    "payload_point: expected 3 finite numbers (m, end-effector frame) or None, "
                    f"got {self.payload_point!r}"
                )
            object.__setattr__(self, "payload_point", point)

    def carried(self, assembler: AssemblerConfig) -> AssemblerConfig:
        """The description with the payload the simulated robot carries (its own if unset)."""
        changes: dict = {}
        if self.payload_mass is not None:
            changes["payload_mass"] = float(self.payload_mass)
        if self.payload_point is not None:
            changes["payload_point"] = self.payload_point
        return assembler.replace(**changes) if changes else assembler


@dataclasses.dataclass(frozen=True)
class SimStats:
    """Frame counters since start; last_error is the latest problem the device side saw."""

    sent: int
    received: int
    dropped: int
    send_errors: int
    bad_frames: int
    heartbeats: int
    last_error: str


def leg_indices(legs) -> list[int]:
    """``legs`` (any iterable of flat leg indices) as a list; ValueError naming one that is
    no index 0..23 (a bool, a float, a negative index that numpy would wrap)."""
    out = list(legs)
    for k in out:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < NUM_LEGS:
            raise ValueError(f"leg {k!r} is not a leg index 0..{NUM_LEGS - 1}")
    return [int(k) for k in out]


def rest_lengths(config: AssemblerConfig) -> np.ndarray:
    """(24,) m, every SP at its rest pose."""
    return np.concatenate(
        [leg_lengths(config.sp(i), config.sp(i).T_bottom_top_rest) for i in range(config.num_sps)]
    )


class Simulator:
    """Device side of the leg bus on a python-can bus (usually ``virtual``).

    Args:
        bus: the bus to serve; closed by :meth:`close` only if ``owns_bus``.
        assembler: robot description (4 SPs): stroke, statics.
        config: simulator settings.
        protocol: the DBC protocol (the packaged one if None).
    """

    def __init__(
        self,
        bus: can.BusABC,
        assembler: AssemblerConfig,
        config: SimConfig = SimConfig(),
        protocol: Protocol | None = None,
        owns_bus: bool = False,
    ):
        self.bus = bus
        self.protocol = protocol or load_protocol()
        self.config = config
        self._owns_bus = owns_bus
        initial = (
            rest_lengths(assembler) if config.initial_lengths is None else config.initial_lengths
        )
        limits = ActuatorLimits(
            config.velocity_max,
            config.acceleration_max,
            assembler.length_min,
            assembler.length_max,
        )
        self._bank = ActuatorBank(limits, initial)
        self._rng = np.random.default_rng(config.seed)
        offsets = np.zeros(NUM_LEGS) if config.force_offsets is None else config.force_offsets
        self._cells = LoadCells(
            config.carried(assembler),
            config.force_noise_std,
            offsets,
            self._rng,
            self.protocol.force_full_scale,
        )
        self._status_period = self.protocol.status_period
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._silent_feedback = np.zeros(NUM_LEGS, dtype=bool)
        self._silent_cells = np.zeros(NUM_LEGS, dtype=bool)
        self._drop_rate = 0.0
        self._counts = dict(
            sent=0, received=0, dropped=0, send_errors=0, bad_frames=0, heartbeats=0
        )
        self._last_error = ""
        self._last_counter: int | None = None
        now = time.monotonic()
        self._t = now  # the actuators are integrated up to here
        self._last_heartbeat = now
        self._next_status = now
        self._sent_status: tuple | None = None
        self._started: float | None = None  # monotonic s of start(): sim time 0
        self._schedule = sorted(config.stuck_schedule, key=lambda s: s.at)

    @classmethod
    def open(
        cls,
        interface: str,
        channel: str,
        assembler: AssemblerConfig,
        config: SimConfig = SimConfig(),
        **bus_kwargs,
    ) -> "Simulator":
        """A simulator on its own new python-can bus (closed with the simulator)."""
        return cls(
            can.Bus(interface=interface, channel=channel, **bus_kwargs),
            assembler,
            config,
            owns_bus=True,
        )

    # -- life cycle --

    def start(self) -> "Simulator":
        if self._thread is not None:
            raise RuntimeError("simulator already started")
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="assembler-sim", daemon=True)
        self._thread.start()
        return self

    @property
    def native_thread_id(self) -> int | None:
        """The device thread's OS thread id (for CPU accounting), None before start."""
        return None if self._thread is None else self._thread.native_id

    def close(self) -> None:
        """Stop the device thread (bounded wait) and close the bus if it is ours."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=CLOSE_TIMEOUT)
            if self._thread.is_alive():
                raise RuntimeError(f"simulator thread did not stop within {CLOSE_TIMEOUT:g} s")
        if self._owns_bus:
            self.bus.shutdown()

    def __enter__(self) -> "Simulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- observation (copies, thread-safe) --

    def positions(self) -> np.ndarray:
        """(24,) m, true actuator lengths now."""
        with self._lock:
            self._advance(time.monotonic())
            return self._bank.positions.copy()

    def states(self) -> tuple[np.ndarray, np.ndarray]:
        """((24,) ActuatorState values, (24,) Fault values)."""
        with self._lock:
            return self._bank.states.copy(), self._bank.faults.copy()

    def true_forces(self) -> np.ndarray:
        """(24,) N, noise-free statics at the current (wire-rounded) lengths, with the
        carried payload and any external force."""
        with self._lock:
            return self._cells.true_forces(np.round(self._bank.positions, 6))

    def sim_time(self) -> float:
        """s since :meth:`start` (0 before it): the clock of ``SimConfig.stuck_schedule``."""
        return 0.0 if self._started is None else time.monotonic() - self._started

    def stuck(self) -> tuple[np.ndarray, np.ndarray]:
        """((24,) bool stuck, (24,) Fault values a stuck actuator reports, Fault.NONE none)."""
        with self._lock:
            return self._bank.stuck.copy(), self._bank.stuck_faults.copy()

    def stats(self) -> SimStats:
        with self._lock:
            return SimStats(**self._counts, last_error=self._last_error)

    # -- fault injection --

    # ``legs``: flat leg indices 0..23; a bad one is a ValueError naming it (leg_indices)

    def silence_feedback(self, legs, silenced: bool = True) -> None:
        """Stop (or resume) sending the ActuatorFeedback frame of each leg in ``legs``.

        A frame carries 3 legs, so its two neighbours fall silent with it."""
        legs = leg_indices(legs)
        with self._lock:
            self._silent_feedback[legs] = silenced

    def silence_load_cells(self, legs, silenced: bool = True) -> None:
        """Stop (or resume) sending the LoadCell frame of each leg in ``legs`` (3 legs a frame)."""
        legs = leg_indices(legs)
        with self._lock:
            self._silent_cells[legs] = silenced

    def stick(self, legs, stuck: bool = True, fault: Fault | None = None) -> None:
        """Jam (or free) actuators: they stop dead and hold their length, whatever they are
        told. With a ``fault`` a jammed one reports FAULT with that code (also after ENABLE,
        while jammed; freed, the fault stays latched until ENABLE); without, it reports none."""
        fault = None if fault is None else Fault(fault)
        legs = leg_indices(legs)
        with self._lock:
            self._advance(time.monotonic())
            self._bank.stick(legs, stuck, fault)

    def spike_load_cell(self, legs, force: float) -> None:
        """Add ``force`` N to the readings of ``legs`` until spiked again with 0."""
        legs = leg_indices(legs)
        if not is_finite_number(force):
            raise ValueError(f"spike force: expected a finite number of N, got {force!r}")
        with self._lock:
            self._cells.spikes[legs] = force

    def freeze_load_cells(self, legs, frozen: bool = True) -> None:
        """A stuck sensor: the load cells of ``legs`` keep sending their last reading exactly
        (no noise, no change) until freed with ``frozen=False``."""
        legs = leg_indices(legs)
        with self._lock:
            self._cells.freeze(legs, frozen)

    def kill_load_cells(self, legs, dead: bool = True) -> None:
        """A dead sensor (a broken wire): the load cells of ``legs`` read 0.000 N, their
        frames still sent, until revived with ``dead=False``."""
        legs = leg_indices(legs)
        with self._lock:
            self._cells.kill(legs, dead)

    def drift_load_cells(self, legs, rate: float) -> None:
        """From now on each reading of ``legs`` drifts by ``rate`` N/s (its drift starts again
        from 0; rate 0 stops and removes it)."""
        legs = leg_indices(legs)
        with self._lock:
            self._cells.drift(legs, rate, self.sim_time())

    def apply_external_force(self, plate: int, force, point=(0.0, 0.0, 0.0)) -> None:
        """Push plate ``plate`` (1..4, 4 the end effector) with ``force`` (3,) N, base frame,
        at ``point`` (3,) m of the plate's frame, until set again (a zero force removes it):
        the load cells read the statics with that wrench at every pose."""
        with self._lock:
            self._cells.apply_external_force(plate, force, point)

    def fault_actuator(self, legs, fault: Fault) -> None:
        """Latch an actuator fault (it holds and reports FAULT until ENABLE)."""
        legs = leg_indices(legs)
        with self._lock:
            self._advance(time.monotonic())
            self._bank.fault(legs, Fault(fault))

    def set_drop_rate(self, rate: float) -> None:
        """Drop each frame sent or received by the devices with probability ``rate``."""
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"drop rate must lie in [0, 1], got {rate}")
        with self._lock:
            self._drop_rate = float(rate)

    def inject_error_frame(self, error_class: int, controller: int = 0) -> None:
        """Put a controller error frame (protocol.ERR_*, CRTL_*) on the bus, as the host's
        CAN controller would report it (virtual bus: SocketCAN does not carry error frames)."""
        with self._lock:
            self._send(error_frame(error_class, controller))

    # -- device thread --

    def _run(self) -> None:
        if self.config.thread_priority:
            try:
                os.sched_setscheduler(
                    0, os.SCHED_FIFO, os.sched_param(self.config.thread_priority)
                )
            except OSError as e:
                self._last_error = (
                    f"normal scheduling: SCHED_FIFO {self.config.thread_priority} refused ({e})"
                )
        while not self._stop.is_set():
            with self._lock:
                wake = min(self._next_status, self._last_heartbeat + self.config.heartbeat_timeout)
            timeout = min(max(wake - time.monotonic(), 0.0), IDLE_WAKE)
            try:
                msg = self.bus.recv(timeout=timeout)
            except can.CanError as e:
                with self._lock:
                    self._last_error = f"receive failed: {e}"
                self._stop.wait(IDLE_WAKE)
                continue
            with self._lock:
                now = time.monotonic()
                self._advance(now)
                self._jam_due(now)
                if msg is not None:
                    self._handle(msg, now)
                # judged when nothing is queued: a device thread that ran late must not take
                # the heartbeats still waiting in its queue for a silent host (hardware has
                # its own CPU; this thread shares a GIL)
                if msg is None and now - self._last_heartbeat > self.config.heartbeat_timeout:
                    self._bank.heartbeat_lost()
                self._send_status(now)

    def _jam_due(self, now: float) -> None:
        """Apply the scheduled jams due by ``now`` (the actuators integrated up to it)."""
        assert self._started is not None  # the device thread runs after start()
        while self._schedule and now - self._started >= self._schedule[0].at:
            s = self._schedule.pop(0)
            self._bank.stick([s.leg], True, s.fault)

    def _advance(self, now: float) -> None:
        self._bank.advance(now - self._t)
        self._t = now

    def _dropped(self) -> bool:
        if self._drop_rate > 0 and self._rng.random() < self._drop_rate:
            self._counts["dropped"] += 1
            return True
        return False

    def _handle(self, msg: can.Message, now: float) -> None:
        if self._dropped():
            return
        self._counts["received"] += 1
        try:
            frame = self.protocol.decode(msg)
        except ProtocolError as e:
            self._counts["bad_frames"] += 1
            self._last_error = str(e)
            return
        if isinstance(frame, SetpointFrame):
            g = frame.group
            self._bank.set_targets(slice(g * GROUP_LEGS, (g + 1) * GROUP_LEGS), frame.positions)
        elif isinstance(frame, CommandFrame):
            self._bank.command(frame.command)
        elif isinstance(frame, HeartbeatFrame) and frame.counter != self._last_counter:
            self._last_counter = frame.counter
            self._last_heartbeat = now
            self._counts["heartbeats"] += 1
            self._sample(now)

    def _sample(self, now: float) -> None:
        """Answer a heartbeat: feedback and load-cell frames of the wire-rounded lengths."""
        assert self._started is not None  # the device thread runs after start()
        lengths = np.round(self._bank.positions, 6)
        feedback = self.protocol.feedback(lengths)
        try:
            cells = self.protocol.load_cells(self._cells.read(lengths, now - self._started))
        except LoadCellError as e:  # no statics: the host sees the load cells go stale
            self._last_error = str(e)
            cells = []
        for g, msg in enumerate(feedback):
            if not self._silent_feedback[g * GROUP_LEGS : (g + 1) * GROUP_LEGS].any():
                self._send(msg)
        for g, msg in enumerate(cells):
            if not self._silent_cells[g * GROUP_LEGS : (g + 1) * GROUP_LEGS].any():
                self._send(msg)

    def _send_status(self, now: float) -> None:
        current = (tuple(self._bank.states), tuple(self._bank.faults))
        if now < self._next_status and current == self._sent_status:
            return
        for msg in self.protocol.status(*current):
            self._send(msg)
        self._sent_status = current
        self._next_status = now + self._status_period

    def _send(self, msg: can.Message) -> None:
        if self._dropped():
            return
        try:
            self.bus.send(msg, timeout=0)
            self._counts["sent"] += 1
        except can.CanError as e:
            self._counts["send_errors"] += 1
            self._last_error = f"send failed: {e}"
