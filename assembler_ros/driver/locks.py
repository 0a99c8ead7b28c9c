"""The locked legs of the driver's degraded mode (issue 15, part 3).

A leg that can no longer move (a jammed actuator, one that reports FAULT) can be *locked* by
the operator: the driver then holds it at a fixed length and carries on with the other 23.
Nothing is locked automatically. With legs locked the driver

- accepts only trajectories that keep each locked leg within ``goal_tolerance`` of its held
  length (:func:`trajectory_violation`, at the points on load; ``trajectory.Plan.check`` on
  the interpolated curve at execute);
- lets a locked actuator report FAULT without blocking enable or execute (the monitor reports
  it as a WARN), while every other state but ENABLED on a locked leg, and every fault of an
  unlocked one, still stops and holds;
- watches that each locked leg stays within ``goal_tolerance`` of its held length
  (:func:`moved`: an ERROR that holds, and blocks enable until the leg is locked again where
  it stands).

:func:`parse_request` turns an operator's request (joint names and lengths, NaN for "where it
stands") into the new set, or a :class:`LockError` naming the problem; :func:`unlock_refusal`
says why a leg cannot be unlocked (it must report ENABLED and track its setpoint). The set is
the immutable :class:`Locks`, replaced (never changed) on every change. No rclpy.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from assembler_ros.can.legs import NUM_LEGS, leg_index, leg_name
from assembler_ros.can.protocol import ActuatorState
from assembler_ros.driver.config import LIMIT_SLACK, DriverConfig


class LockError(ValueError):
    """A refused lock request; the message is the reason."""


@dataclasses.dataclass(frozen=True, eq=False)
class Locks:
    """The locked legs: flat indices (ascending) and the lengths they are held at (m), and
    the epoch s of the change that made this set."""

    legs: tuple[int, ...] = ()
    lengths: tuple[float, ...] = ()
    stamp: float = 0.0

    @classmethod
    def of(cls, held: dict[int, float]) -> "Locks":
        """The set ``held`` (flat index -> m), stamped now."""
        legs = tuple(sorted(held))
        return cls(legs, tuple(float(held[k]) for k in legs), time.time())

    def __bool__(self) -> bool:
        return bool(self.legs)

    def __len__(self) -> int:
        return len(self.legs)

    def as_dict(self) -> dict[int, float]:
        return dict(zip(self.legs, self.lengths))

    @property
    def mask(self) -> np.ndarray:
        """(24,) bool, True on a locked leg."""
        out = np.zeros(NUM_LEGS, dtype=bool)
        out[list(self.legs)] = True
        return out

    @property
    def held(self) -> np.ndarray:
        """(24,) m, the held length of each locked leg, NaN elsewhere."""
        out = np.full(NUM_LEGS, np.nan)
        out[list(self.legs)] = self.lengths
        return out

    @property
    def names(self) -> list[str]:
        return [leg_name(k) for k in self.legs]

    def describe(self) -> str:
        """``"sp1_leg3 at 0.480437 m, sp2_leg0 at 0.5 m"``, or ``"none"``."""
        return ", ".join(
            f"{leg_name(k)} at {v:.6f} m" for k, v in zip(self.legs, self.lengths)
        ) or ("none")


NO_LOCKS = Locks()


def parse_request(
    names: Sequence[str],
    positions: Sequence[float],
    measured: np.ndarray,
    current: Locks,
    config: DriverConfig,
) -> dict[int, float]:
    """The locked set a request asks for: flat index -> held length (m). LockError on the
    first problem.

    ``names`` are the legs to be locked (every leg not named is to be unlocked: the request is
    the whole set); ``positions`` empty, or one length per name: NaN means the leg's held
    length if it is locked already, else its measured length now (``measured`` (24,) m); a
    number must lie inside the stroke [length_min, length_max] and within goal_tolerance of
    the measured length (a leg is locked where it stands, not moved there)."""
    names, positions = list(names), list(positions)
    if positions and len(positions) != len(names):
        raise LockError(
            f"position has {len(positions)} values for {len(names)} names: give one length "
            "per name (NaN: where it stands), or none"
        )
    seen: set[str] = set()
    out: dict[int, float] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise LockError(f"joint {name!r} appears twice in the lock request")
        seen.add(name)
        try:
            k = leg_index(name)
        except KeyError as e:
            raise LockError(str(e.args[0])) from None
        try:
            value = float(positions[i]) if positions else math.nan
        except (TypeError, ValueError):
            raise LockError(f"the length of {name} is not a number: {positions[i]!r}") from None
        here = float(measured[k])
        if math.isnan(value):
            if k in current.legs:
                out[k] = current.as_dict()[k]
                continue
            if not math.isfinite(here):
                raise LockError(f"no feedback from {name}: cannot lock it at its measured length")
            value = here
            what = "measured length"
        elif not math.isfinite(value):
            raise LockError(f"the length of {name} is {value}, not finite")
        else:
            what = "lock"
        if value < config.length_min - LIMIT_SLACK or value > config.length_max + LIMIT_SLACK:
            raise LockError(
                f"{what} of {name} {value:.6f} m is outside the stroke "
                f"[{config.length_min}, {config.length_max}] m"
            )
        if what == "lock":
            if not math.isfinite(here):
                raise LockError(f"no feedback from {name}: cannot check it stands at {value} m")
            if abs(value - here) > config.goal_tolerance:
                raise LockError(
                    f"lock of {name} at {value:.6f} m is {1e3 * abs(value - here):.3f} mm from "
                    f"its measured length {here:.6f} m (goal_tolerance "
                    f"{1e3 * config.goal_tolerance:g} mm): a leg is locked where it stands"
                )
        out[k] = value
    return out


def unlock_refusal(
    k: int, state: int, measured: float, setpoint: float | None, config: DriverConfig
) -> str | None:
    """Why leg ``k`` cannot be unlocked, or None: it must report ENABLED (``state``) and track
    its ``setpoint`` (m, None when none is streamed): measured within goal_tolerance of it."""
    name = leg_name(k)
    if setpoint is None:
        return f"cannot unlock {name}: no setpoint is held (enable first)"
    if state != ActuatorState.ENABLED:
        label = ActuatorState(state).name.lower() if state in set(ActuatorState) else "unknown"
        return f"cannot unlock {name}: it reports {label}, not enabled (enable first)"
    error = abs(measured - setpoint)
    if not error <= config.goal_tolerance:
        return (
            f"cannot unlock {name}: it does not track its setpoint ({1e3 * error:.3f} mm off, "
            f"goal_tolerance {1e3 * config.goal_tolerance:g} mm)"
        )
    return None


def moved(locks: Locks, measured: np.ndarray, tolerance: float) -> list[tuple[int, float]]:
    """The locked legs whose ``measured`` (24,) m length is farther than ``tolerance`` m from
    their held length (or unknown), with that distance (m, NaN when unknown)."""
    out = []
    for k, held in zip(locks.legs, locks.lengths):
        error = abs(float(measured[k]) - held)
        if not error <= tolerance:
            out.append((k, error))
    return out


def trajectory_violation(
    positions: np.ndarray, locks: Locks, tolerance: float, where
) -> str | None:
    """Why ``positions`` (T, 24) m move a locked leg beyond ``tolerance`` m of its held length,
    or None; ``where(t)`` names row t (``"point 3"``, ``"interpolated at t = 1.250 s"``)."""
    if not locks:
        return None
    legs = np.array(locks.legs)
    error = np.abs(positions[:, legs] - np.array(locks.lengths))
    if not np.any(error > tolerance):
        return None
    t, i = map(int, np.argwhere(error > tolerance)[0])  # the first offending row
    k = int(legs[i])
    return (
        f"{where(t)}: the locked leg {leg_name(k)} is at {positions[t, k]:.6f} m, "
        f"{1e3 * error[t, i]:.3f} mm from its held length {locks.lengths[i]:.6f} m "
        f"(goal_tolerance {1e3 * tolerance:g} mm): plan with it held"
    )
