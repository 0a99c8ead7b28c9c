"""What may go on the wire: the setpoint guard and the braking ramp of a stop.

The guard is the last check before a HostSetpoint frame is encoded: a setpoint that is
not finite, lies outside [length_min, length_max], or moved faster than velocity_max
since the previous sent setpoint is refused (never sent, never clamped). The interval a
step may span is capped at ``config.step_interval_max``: after a longer gap (a frozen
loop) the actuators have been holding, so the gap buys no extra travel. The braking ramp
takes each leg's commanded velocity to zero at acceleration_max, integrated exactly, so a
stop decelerates instead of jumping and never commands more than the stopping distance
v^2 / (2 a). Arrays are (24,) m or m/s.
"""

from __future__ import annotations

import numpy as np

from assembler_ros.can.legs import leg_name
from assembler_ros.core.checks import first_nonfinite
from assembler_ros.driver.config import DriverConfig

WIRE_SLACK = 1e-6  # m: the wire rounds each setpoint to 1 um, so a step may look 1 um longer


def setpoint_violation(
    setpoints: np.ndarray, previous: np.ndarray | None, dt: float, config: DriverConfig
) -> str | None:
    """Why ``setpoints`` must not be sent, or None. ``previous`` is the last sent set
    (None right after an enable), ``dt`` s the time since it was sent."""
    bad = first_nonfinite(setpoints)
    if bad is not None:
        return f"setpoint of {leg_name(bad[0])} is {setpoints[bad]}, not finite"
    out = np.flatnonzero(config.outside_limits(setpoints))
    if out.size:
        j = int(out[0])
        return (
            f"setpoint of {leg_name(j)} {setpoints[j]:.6f} m is outside "
            f"[{config.length_min}, {config.length_max}] m"
        )
    if previous is None:
        return None
    step = np.abs(setpoints - previous)
    allowed = config.velocity_max * min(dt, config.step_interval_max) + WIRE_SLACK
    j = int(np.argmax(step - allowed))
    if step[j] > allowed:
        return (
            f"setpoint of {leg_name(j)} moves {1e3 * step[j]:.4f} mm in {1e3 * dt:.2f} ms "
            f"({step[j] / dt:.4g} m/s), above velocity_max {config.velocity_max} m/s"
        )
    return None


def brake(
    positions: np.ndarray, velocities: np.ndarray, dt: float, acceleration_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the stop ramp under constant deceleration a = acceleration_max.

    Each leg brakes for tau = min(dt, |v| / a): v' = v - sign(v) a tau and
    x' = x + sign(v) (|v| tau - a tau^2 / 2), so a leg that comes to rest within the step
    travels exactly its stopping distance v^2 / (2 a), however long dt is. The caller caps
    dt (``step_interval_max``). Returns (positions, velocities)."""
    speed = np.abs(velocities)
    tau = np.minimum(dt, speed / acceleration_max)
    travel = speed * tau - 0.5 * acceleration_max * tau * tau
    return positions + np.sign(velocities) * travel, velocities - np.sign(
        velocities
    ) * acceleration_max * tau
