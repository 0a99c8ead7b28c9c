"""24-leg trajectories: validation as ros2_control's joint_trajectory_controller does, and
interpolation into the setpoints the driver streams.

A trajectory is the message's data without ROS types: joint names and points of
(time_from_start s, positions m, velocities m/s, accelerations m/s^2). Validation
(:func:`validate`) checks the joint set (the 24 ``sp<i>_leg<j>`` names, any order, each
once), a non-empty point list, per-point sizes (velocities and accelerations all present
or all absent), finite values, strictly increasing times from >= 0, positions inside
[length_min, length_max], velocities inside +-velocity_max, a trajectory that ends at
rest, and then samples the interpolated curve to check it stays inside the limits
between the points too. The first error found is raised as :class:`TrajectoryError`.

The point count and the duration are bounded (``trajectory_points_max``,
``trajectory_duration_max``) before anything is allocated, and the curve is checked in
chunks of CHECK_CHUNK samples, so validating the largest accepted trajectory never holds
the GIL (which the control loop needs) for more than a few ms at a time.

Interpolation (:class:`Plan`) follows joint_trajectory_controller: linear with positions
only, cubic Hermite with velocities, quintic with accelerations (scipy BPoly). Execution
starts at the driver's current (held) setpoint at t = 0, at rest; a first point at
t = 0 is that start (it must then be at rest), one at t > 0 is reached from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import BPoly, PPoly

from assembler_ros.can.legs import LEG_NAMES, NUM_LEGS, leg_index, leg_name
from assembler_ros.core.checks import finite_array, first_nonfinite
from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.locks import Locks, trajectory_violation

REST_VELOCITY = 1e-6  # m/s: an end (or t = 0 start) velocity below this counts as at rest
SAMPLES_PER_CYCLE = 4  # the interpolated curve is checked this densely per control period
CHECK_CHUNK = 2048  # samples evaluated per numpy call of the check (a few ms of GIL at most)


class TrajectoryError(ValueError):
    """A rejected trajectory; the message is the reason."""


@dataclasses.dataclass(frozen=True)
class TrajectoryPoint:
    """One JointTrajectoryPoint as plain numbers, in the message's joint order."""

    time_from_start: float
    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """A validated trajectory in flat leg order.

    times: (K,) s, strictly increasing, >= 0. positions: (K, 24) m. velocities and
    accelerations: (K, 24) or None (derivative orders present in the message).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    accelerations: np.ndarray | None

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def _stack(points: Sequence[TrajectoryPoint], field: str, order: list[int]) -> np.ndarray | None:
    """(K, 24) in flat leg order, or None if no point has the field; TrajectoryError on a mix."""
    sizes = [len(getattr(p, field)) for p in points]
    if all(s == 0 for s in sizes):
        return None
    for k, s in enumerate(sizes):
        if s != NUM_LEGS:
            what = "missing" if s == 0 else f"{s} values"
            raise TrajectoryError(
                f"point {k}: {field} {what}, expected {NUM_LEGS} (one per joint) "
                f"in every point or in none"
            )
    try:
        raw = np.array([np.asarray(getattr(p, field), dtype=float) for p in points])
    except (TypeError, ValueError):
        raise TrajectoryError(f"{field}: not numbers") from None
    out = np.empty_like(raw)
    out[:, order] = raw
    bad = first_nonfinite(out)
    if bad is not None:
        k, j = bad
        raise TrajectoryError(f"point {k}: {field} of {leg_name(j)} is {out[k, j]}, not finite")
    return out


def _joint_order(joint_names: Sequence[str]) -> list[int]:
    names = list(joint_names)
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise TrajectoryError(f"joint {n!r} appears twice in joint_names")
        seen.add(n)
        try:
            leg_index(n)
        except KeyError as e:
            raise TrajectoryError(str(e.args[0])) from None
    missing = [n for n in LEG_NAMES if n not in seen]
    if missing:
        raise TrajectoryError(
            f"joint_names lacks {len(missing)} of the {NUM_LEGS} legs: {', '.join(missing)}"
        )
    return [leg_index(n) for n in names]


def validate(
    joint_names: Sequence[str], points: Sequence[TrajectoryPoint], config: DriverConfig
) -> Trajectory:
    """A checked :class:`Trajectory`, or TrajectoryError with the first problem found."""
    order = _joint_order(joint_names)
    check_size(len(points), config)
    times = np.array([float(p.time_from_start) for p in points])
    if finite_array(times) is None:
        raise TrajectoryError("time_from_start is not finite")
    if times[-1] > config.trajectory_duration_max:
        raise TrajectoryError(
            f"the last point is at {times[-1]:.6g} s, beyond trajectory_duration_max "
            f"{config.trajectory_duration_max:g} s"
        )
    if times[0] < 0:
        raise TrajectoryError(f"point 0: time_from_start {times[0]} s is negative")
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise TrajectoryError(
            f"point {k}: time_from_start {times[k]} s does not increase strictly "
            f"(point {k - 1} is at {times[k - 1]} s)"
        )
    if times[-1] == 0:
        raise TrajectoryError(
            "the last point is at time_from_start 0: a trajectory needs a duration"
        )
    positions = _stack(points, "positions", order)
    if positions is None:
        raise TrajectoryError("positions missing: every point needs 24 positions")
    velocities = _stack(points, "velocities", order)
    accelerations = _stack(points, "accelerations", order)
    if accelerations is not None and velocities is None:
        raise TrajectoryError("accelerations without velocities: give both or velocities alone")
    _check_bounds(positions, config, lambda k: f"point {k}")
    if velocities is not None:
        k, j = map(int, np.unravel_index(np.argmax(np.abs(velocities)), velocities.shape))
        if abs(velocities[k, j]) > config.velocity_max:
            raise TrajectoryError(
                f"point {k}: velocity of {leg_name(j)} {velocities[k, j]:.6g} m/s exceeds "
                f"velocity_max {config.velocity_max} m/s"
            )
        j = int(np.argmax(np.abs(velocities[-1])))
        if abs(velocities[-1, j]) > REST_VELOCITY:
            raise TrajectoryError(
                f"last point: velocity of {leg_name(j)} is {velocities[-1, j]:.6g} m/s; "
                f"a trajectory must end at rest"
            )
    traj = Trajectory(times, positions, velocities, accelerations)
    Plan(traj, positions[0]).check(config)  # the curve between the points, from its own start
    return traj


def check_size(num_points: int, config: DriverConfig) -> None:
    """TrajectoryError unless 1 <= ``num_points`` <= trajectory_points_max: checked first,
    before a point is read."""
    if num_points == 0:
        raise TrajectoryError("no points: a trajectory needs at least one")
    if num_points > config.trajectory_points_max:
        raise TrajectoryError(
            f"{num_points} points, more than trajectory_points_max {config.trajectory_points_max}"
        )


def _check_bounds(positions: np.ndarray, config: DriverConfig, where) -> None:
    outside = config.outside_limits(positions)
    if np.any(outside):
        k, j = np.argwhere(outside)[0]
        raise TrajectoryError(
            f"{where(k)}: position of {leg_name(j)} {positions[k, j]:.6f} m is outside "
            f"[{config.length_min}, {config.length_max}] m"
        )


class Plan:
    """The curve the driver follows: from ``start`` (24,) m at t = 0, at rest, through the points.

    ``sample(t)`` gives (positions (24,) m, velocities (24,) m/s) at t s from the start;
    after the end it holds the last point.
    """

    def __init__(self, trajectory: Trajectory, start: np.ndarray):
        t = trajectory
        orders = [a for a in (t.positions, t.velocities, t.accelerations) if a is not None]
        start_derivatives = [np.asarray(start, dtype=float)] + [np.zeros(NUM_LEGS)] * (
            len(orders) - 1
        )
        knots = np.stack(orders, axis=1)  # (K, orders, 24)
        if t.times[0] == 0.0:
            if t.velocities is not None and np.max(np.abs(t.velocities[0])) > REST_VELOCITY:
                raise TrajectoryError("point 0 at t = 0 is moving; the legs start at rest")
            knots = knots[1:]
            times = t.times[1:]
        else:
            times = t.times
        self.trajectory = trajectory
        self.duration = trajectory.duration
        self.final = trajectory.positions[-1].copy()
        bernstein = BPoly.from_derivatives(
            np.concatenate([[0.0], times]),
            np.concatenate([np.stack(start_derivatives)[None], knots]),
        )
        # the same polynomials in the power basis: evaluated by Horner, far faster for quintics
        self._curve = PPoly.from_bernstein_basis(bernstein)
        self._speed = self._curve.derivative()

    def sample(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at time(s) ``t``: (24,) each, or (T, 24) for an array."""
        t = np.clip(t, 0.0, self.duration)
        return self._curve(t), self._speed(t)

    def check(self, config: DriverConfig, locks: Locks | None = None) -> None:
        """TrajectoryError if the curve leaves the leg limits or exceeds velocity_max anywhere
        on a grid of SAMPLES_PER_CYCLE samples per control period plus the knots, or moves a
        leg of ``locks`` beyond goal_tolerance of its held length."""
        grid = np.arange(0.0, self.duration, config.period / SAMPLES_PER_CYCLE)
        t_all = np.unique(np.concatenate([grid, self.trajectory.times, [self.duration]]))
        for start in range(0, len(t_all), CHECK_CHUNK):
            t = t_all[start : start + CHECK_CHUNK]
            p, v = self.sample(t)
            _check_bounds(p, config, lambda k, t=t: f"interpolated at t = {t[k]:.3f} s")
            if locks:
                locked = trajectory_violation(
                    p,
                    locks,
                    config.goal_tolerance,
                    lambda k, t=t: f"interpolated at t = {t[k]:.3f} s",
                )
                if locked is not None:
                    raise TrajectoryError(locked)
            k, j = map(int, np.unravel_index(np.argmax(np.abs(v)), v.shape))
            if abs(v[k, j]) > config.velocity_max:
                raise TrajectoryError(
                    f"interpolated at t = {t[k]:.3f} s: {leg_name(j)} moves at "
                    f"{abs(v[k, j]):.6g} m/s, above velocity_max {config.velocity_max} m/s "
                    f"(slow the trajectory down)"
                )
