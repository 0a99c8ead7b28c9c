"""24 simulated linear actuators: the device side of the leg bus.

Each actuator tracks its setpoint under velocity and acceleration limits, time-optimally
(it brakes so as to stop on the setpoint), and runs the device state machine the protocol
describes: ENABLE (which also resets a fault) -> ENABLED; DISABLE -> DISABLED (the
self-locking actuator stops and holds at once); QUICK_STOP or a lost heartbeat -> braking
at the acceleration limit, then holding; a setpoint outside the stroke -> FAULT (hold).
A jammed (stuck) actuator holds its length whatever it is told; one stuck with a fault
reports FAULT with that code, also after an ENABLE, for as long as it is stuck (freed, it
keeps the fault until the next ENABLE, as any device fault).
Arrays are (24,) in flat leg order, SI units.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from assembler_ros.can.legs import NUM_LEGS
from assembler_ros.can.protocol import ActuatorState, Command, Fault
from assembler_ros.core.checks import is_finite_number

SUBSTEP = 1e-3  # s, integration step: 1 um of travel at 1 m/s
SETTLED_POSITION = 1e-12  # m from the target: the actuator snaps onto it and stops
SETTLED_VELOCITY = 1e-9  # m/s: ... and is as good as at rest


@dataclasses.dataclass(frozen=True)
class ActuatorLimits:
    """velocity_max m/s, acceleration_max m/s^2; stroke [length_min, length_max] m (end stops)."""

    velocity_max: float
    acceleration_max: float
    length_min: float
    length_max: float

    def __post_init__(self) -> None:
        for name in ("velocity_max", "acceleration_max", "length_min"):
            v = getattr(self, name)
            if not (is_finite_number(v) and v > 0):
                raise ValueError(f"actuator {name} must be finite and > 0, got {v}")
        if not self.length_min < self.length_max:
            raise ValueError(
                "actuator stroke needs length_min < length_max, "
                f"got {self.length_min}, {self.length_max}"
            )


class ActuatorBank:
    """State of the 24 actuators. Not thread-safe: the simulator serialises access.

    Attributes (all (24,)): positions m, velocities m/s, targets m (the setpoints being
    tracked), states ActuatorState values, faults Fault values, stuck bool (a jammed
    actuator: it does not move, whatever it is told), stuck_faults Fault values (what a stuck
    actuator reports: Fault.NONE, it does not notice).
    """

    def __init__(self, limits: ActuatorLimits, positions: np.ndarray):
        positions = np.array(positions, dtype=float)
        if positions.shape != (NUM_LEGS,):
            raise ValueError(f"expected {NUM_LEGS} initial lengths, got shape {positions.shape}")
        self.limits = limits
        self.positions = positions
        self.velocities = np.zeros(NUM_LEGS)
        self.targets = positions.copy()
        self.states = np.full(NUM_LEGS, int(ActuatorState.DISABLED))
        self.faults = np.full(NUM_LEGS, int(Fault.NONE))
        self.stuck = np.zeros(NUM_LEGS, dtype=bool)
        self.stuck_faults = np.full(NUM_LEGS, int(Fault.NONE))

    def command(self, command: Command) -> None:
        """A HostCommand, applied to every actuator."""
        if command is Command.ENABLE:
            self.states[:] = ActuatorState.ENABLED
            self.faults[:] = Fault.NONE
            self.targets = self.positions.copy()  # hold where it stands until a setpoint arrives
            jammed = self.stuck & (self.stuck_faults != Fault.NONE)  # still jammed: still faulty
            self.states[jammed] = ActuatorState.FAULT
            self.faults[jammed] = self.stuck_faults[jammed]
        elif command is Command.DISABLE:
            self.states[:] = ActuatorState.DISABLED
            self.faults[:] = Fault.NONE
            self.velocities[:] = 0.0
        else:
            self.states[self.states == ActuatorState.ENABLED] = ActuatorState.QUICK_STOP

    def set_targets(self, legs: slice, targets: np.ndarray) -> None:
        """Setpoints for legs ``legs``; ignored unless ENABLED; outside the stroke -> FAULT."""
        targets = np.asarray(targets, dtype=float)
        enabled = self.states[legs] == ActuatorState.ENABLED
        inside = (targets >= self.limits.length_min) & (targets <= self.limits.length_max)
        t = self.targets[legs]
        t[enabled & inside] = targets[enabled & inside]
        self.targets[legs] = t
        self.fault(np.arange(NUM_LEGS)[legs][enabled & ~inside], Fault.SETPOINT_RANGE)

    def stick(self, legs, stuck: bool = True, fault: Fault | None = None) -> None:
        """Jam (``stuck``) or free actuators ``legs`` (indices): they stop dead. A jam with a
        ``fault`` reports FAULT with it (an enabled or faulted actuator; a disabled one does
        not notice until it is enabled); freeing leaves a reported fault latched."""
        idx = np.arange(NUM_LEGS)[legs if isinstance(legs, slice) else list(legs)]
        self.stuck[idx] = stuck
        self.velocities[idx] = 0.0
        code = Fault.NONE if not stuck or fault is None else Fault(fault)
        self.stuck_faults[idx] = code
        if code is not Fault.NONE:
            awake = idx[self.states[idx] != ActuatorState.DISABLED]
            self.fault(awake, code)

    def fault(self, legs, fault: Fault) -> None:
        """Latch a fault on ``legs`` (indices): they stop and hold until ENABLE."""
        self.states[legs] = ActuatorState.FAULT
        self.faults[legs] = fault
        self.velocities[legs] = 0.0

    def heartbeat_lost(self) -> None:
        """The host went silent: every enabled actuator quick-stops with HEARTBEAT_TIMEOUT."""
        enabled = self.states == ActuatorState.ENABLED
        self.states[enabled] = ActuatorState.QUICK_STOP
        self.faults[enabled] = Fault.HEARTBEAT_TIMEOUT

    @property
    def moving(self) -> bool:
        """Whether advance() has anything to integrate."""
        tracking = (self.states == ActuatorState.ENABLED) & (self.targets != self.positions)
        return bool(np.any(self.velocities != 0.0) or np.any(tracking & ~self.stuck))

    def advance(self, dt: float) -> None:
        """Integrate ``dt`` seconds in steps of at most SUBSTEP."""
        if dt <= 0 or not self.moving:
            return
        steps = int(np.ceil(dt / SUBSTEP))
        h = dt / steps
        a, vmax = self.limits.acceleration_max, self.limits.velocity_max
        tracking = (self.states == ActuatorState.ENABLED) & ~self.stuck
        braking = (self.states == ActuatorState.QUICK_STOP) & ~self.stuck
        held = ~(tracking | braking)
        self.velocities[held] = 0.0
        for _ in range(steps):
            error = self.targets - self.positions
            # the fastest speed from which the stepped actuator can still stop on the target
            half = 0.5 * a * h
            braking = np.sqrt(half * half + 2.0 * a * np.abs(error)) - half
            speed = np.minimum(np.minimum(vmax, braking), np.abs(error) / h)
            wanted = np.where(tracking, np.sign(error) * speed, 0.0)
            self.velocities = np.where(
                held, 0.0, self.velocities + np.clip(wanted - self.velocities, -a * h, a * h)
            )
            self.positions = self.positions + self.velocities * h
            # mechanical end stops
            at_stop = (self.positions < self.limits.length_min) | (
                self.positions > self.limits.length_max
            )
            if np.any(at_stop):
                self.positions = np.clip(
                    self.positions, self.limits.length_min, self.limits.length_max
                )
                self.velocities[at_stop] = 0.0
        settled = (
            tracking
            & (np.abs(self.targets - self.positions) < SETTLED_POSITION)
            & (np.abs(self.velocities) < SETTLED_VELOCITY)
        )
        self.positions[settled] = self.targets[settled]
        self.velocities[settled] = 0.0
