"""Time parameterisation of a leg-space path under velocity and acceleration limits.

The trajectory between waypoints is the cubic Hermite spline through the waypoint leg
lengths with PCHIP (Fritsch-Carlson) slopes, at rest at both ends. PCHIP slopes keep
every segment monotone, so a leg never leaves the range spanned by its two waypoints:
waypoints inside [L_min, L_max] give a trajectory inside it. Segment durations start at
the velocity-limited minimum and are stretched until the spline's exact per-segment
velocity and acceleration maxima respect the limits. Executors that interpolate the
JointTrajectory (positions + velocities) with cubic Hermite segments reproduce it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

MIN_SEGMENT = 1e-3  # s: a segment with no motion still takes this long (strictly increasing times)
STRETCH_MARGIN = 1.001  # each stretch overshoots a little so the iteration ends
MAX_ROUNDS = 200


class TimingError(ValueError):
    """The limits cannot be met (non-positive limits or no convergence)."""


@dataclasses.dataclass(frozen=True)
class Timing:
    """times: (K,) s from the first waypoint; velocities: (K, M) m/s at the waypoints;
    peak_velocity, peak_acceleration: the spline's maxima over all legs (m/s, m/s^2)."""

    times: np.ndarray
    velocities: np.ndarray
    peak_velocity: float
    peak_acceleration: float

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def hermite(times: np.ndarray, positions: np.ndarray) -> CubicHermiteSpline:
    """The trajectory: cubic Hermite through (K, M) positions, PCHIP slopes, zero at the ends."""
    if len(times) < 2:
        raise ValueError("a spline needs at least two waypoints")
    slopes = PchipInterpolator(times, positions, axis=0).derivative()(times)
    slopes[0] = slopes[-1] = 0.0
    return CubicHermiteSpline(times, positions, slopes, axis=0)


def segment_peaks(spline: CubicHermiteSpline) -> tuple[np.ndarray, np.ndarray]:
    """Exact max |velocity| and |acceleration| of each segment, over all legs: (K-1,), (K-1,).

    On a segment q = c0 d^3 + c1 d^2 + c2 d + c3: the acceleration 6 c0 d + 2 c1 is
    extreme at the ends; the velocity 3 c0 d^2 + 2 c1 d + c2 at the ends or at its vertex.
    """
    c = spline.c  # (4, K-1, M)
    h = np.diff(spline.x)[:, None]
    c0, c1, c2 = c[0], c[1], c[2]
    acc = np.maximum(np.abs(2 * c1), np.abs(6 * c0 * h + 2 * c1))
    v_end = np.abs(3 * c0 * h**2 + 2 * c1 * h + c2)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_star = np.where(c0 != 0, -c1 / (3 * c0), -1.0)
    inside = (d_star > 0) & (d_star < h)
    v_vertex = np.where(inside, np.abs(3 * c0 * d_star**2 + 2 * c1 * d_star + c2), 0.0)
    vel = np.maximum.reduce([np.abs(c2), v_end, v_vertex])
    return vel.max(axis=1), acc.max(axis=1)


def _trapezoid_durations(step: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """First guess: segment durations of the rest-to-rest trapezoid along the path.

    s is the path length in the max-leg metric (step: (K-1,) m per segment); the speed at
    each waypoint is min(v_max, sqrt(2 a s), sqrt(2 a (S - s))) (accelerate from the start,
    brake into the end), and a segment takes its length over its mean end speed. Being
    global, the guess does not depend on how densely the path is sampled; the stretch
    loop then only corrects what the spline's corners add.
    """
    s = np.concatenate([[0.0], np.cumsum(step)])
    speed = np.minimum.reduce(
        [np.full(s.shape, v_max), np.sqrt(2 * a_max * s), np.sqrt(2 * a_max * (s[-1] - s))]
    )
    mean = 0.5 * (speed[1:] + speed[:-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(mean > 0, step / mean, 0.0)
    return np.maximum(dt, MIN_SEGMENT)


def time_parameterise(positions: np.ndarray, v_max: float, a_max: float) -> Timing:
    """Waypoint times so the Hermite trajectory keeps every leg within the limits.

    Args:
        positions: (K, M) m, leg lengths at the waypoints (M legs, e.g. 24).
        v_max: m/s; a_max: m/s^2, the same for every leg.
    """
    positions = np.asarray(positions, dtype=float)
    if not (v_max > 0 and a_max > 0):
        raise TimingError(f"limits must be positive, got v_max={v_max}, a_max={a_max}")
    k = len(positions)
    if k == 1:
        return Timing(np.zeros(1), np.zeros_like(positions), 0.0, 0.0)
    dt = _trapezoid_durations(np.max(np.abs(np.diff(positions, axis=0)), axis=1), v_max, a_max)
    for _ in range(MAX_ROUNDS):
        times = np.concatenate([[0.0], np.cumsum(dt)])
        spline = hermite(times, positions)
        vel, acc = segment_peaks(spline)
        factor = np.maximum(vel / v_max, np.sqrt(acc / a_max))
        if np.all(factor <= 1.0):
            return Timing(times, spline(times, 1), float(vel.max()), float(acc.max()))
        over = factor > 1.0
        dt[over] *= factor[over] * STRETCH_MARGIN
    raise TimingError(f"time parameterisation did not meet the limits in {MAX_ROUNDS} rounds")
