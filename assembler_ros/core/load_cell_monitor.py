"""Load-cell discrepancy monitor: which load cells disagree with the statics, and how.

Fed one sample per measured pose: the residual r = (reading - offset) - model of every leg,
the raw reading and the model's force. A leg's threshold is ``threshold_sigma`` times its
noise (the calibration's, else the configured one). A leg whose |r| stays above its
threshold for longer than ``hold_time`` is flagged, and told apart where the data allow:

- **dead**: it reads 0.000 N (|reading| < 1 mN, one wire step) while the model is not ~0;
- **stuck**: its reading has not changed by one wire step for ``stuck_time`` although the
  noise should move it (flagged whatever the residual: a stuck cell at rest agrees);
- **drifting**: the residual's least-squares slope over the flagged run (at most
  ``drift_window``) exceeds ``drift_rate`` and ``DRIFT_SIGMAS`` of its standard error, and
  the run lies on that line to within ``LINE_FIT_SIGMAS`` noise std (RMS);
- **offset**: otherwise (a step that then stays).

Before legs are named, the residuals (their mean over the last ``hold_time``) are fitted by
one external wrench on the end effector (:func:`fit_end_effector_load`): a payload other
than the model's, or a steady push, changes every SP's legs by the statics of that wrench;
when the fit leaves every leg under its threshold the report names the load, not the legs.
A single-leg fault does not fit (the other SPs' legs see no change).

Levels: a flagged leg is ``warn``; ``error`` when its |mean residual| exceeds
``error_sigma`` times its noise or it has been flagged for longer than ``error_time``; the
end-effector load is ``warn`` (the leg-force check bounds its size). Forces in N, times in
s (any one clock, e.g. the JointState stamps), (M,) arrays in flat leg order.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from assembler_ros.core.calibration import WIRE_RESOLUTION
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.statics import leg_jacobian, leg_joints

DEAD_READING = WIRE_RESOLUTION  # N: |reading| below one wire step reads 0.000 N
CHANGE = 0.5 * WIRE_RESOLUTION  # N: a reading that moved less than half a step did not change
# a drift's slope is this many of its standard errors from 0 (at 3, 3 of 200 simulated offset
# steps were called a drift at some sample; at 4, none)
DRIFT_SIGMAS = 4.0
# a drift's samples lie on their line to within this many noise std (RMS): a run holding a
# step fits no line that well
LINE_FIT_SIGMAS = 2.0
HISTORY = 1000  # samples kept for the drift slope (10 s at 100 Hz)
MIN_FIT_SAMPLES = 3  # samples a slope needs
LEVELS = ("ok", "warn", "error")


@dataclasses.dataclass(frozen=True, eq=False)
class MonitorSettings:
    """noise_std: (M,) N per leg, at least the wire resolution. The rest as the module
    docstring: threshold_sigma and error_sigma multiply noise_std; hold_time, error_time,
    stuck_time and drift_window in s; drift_rate in N/s."""

    noise_std: np.ndarray
    threshold_sigma: float
    hold_time: float
    error_sigma: float
    error_time: float
    drift_rate: float
    drift_window: float
    stuck_time: float

    @property
    def threshold(self) -> np.ndarray:
        """(M,) N, the |residual| above which a leg disagrees."""
        return self.threshold_sigma * self.noise_std

    @property
    def error_level(self) -> np.ndarray:
        """(M,) N, the |residual| above which a flagged leg is an error."""
        return self.error_sigma * self.noise_std


def noise_levels(calibrated: np.ndarray, configured: float) -> np.ndarray:
    """(M,) N, the noise each threshold scales: the calibration's (``calibrated`` (M,) N,
    NaN where unknown) else ``configured``, never below the wire resolution (a reading is
    not known better than that)."""
    calibrated = np.asarray(calibrated, dtype=float)
    return np.maximum(np.where(np.isfinite(calibrated), calibrated, configured), WIRE_RESOLUTION)


@dataclasses.dataclass(frozen=True)
class LegFlag:
    """One flagged load cell: flat index ``leg``, ``kind`` (offset / drifting / stuck /
    dead), ``level`` (warn / error), ``text`` (one line, starting with the joint name),
    ``value`` (N: mean residual, stuck reading, model force; N/s: drift rate) and
    ``duration`` s (flagged run or time unchanged)."""

    leg: int
    kind: str
    level: str
    text: str
    value: float
    duration: float


@dataclasses.dataclass(frozen=True, eq=False)
class LoadCellReport:
    """status: ok / warn / error (the worst of the flags). message: one line. flags: the
    named legs. end_effector: (6,) [N m, N] the external wrench [moment about the base
    origin; force] fitted in the base frame when the residuals fit one (then reported
    instead of legs), else None. max_abs_residual: N over the finite legs (NaN for none),
    at ``worst`` (flat index, -1 for none). nonfinite: (M,) non-finite readings counted
    since the monitor started."""

    status: str
    message: str
    flags: tuple[LegFlag, ...]
    end_effector: np.ndarray | None
    max_abs_residual: float
    worst: int
    nonfinite: np.ndarray


def end_effector_load_map(config: AssemblerConfig, T_base_plate: np.ndarray) -> np.ndarray:
    """The residuals an external wrench E on the end effector makes: every SP carries it,

        r_i = -Jt_i^{-1} E        (SP i = 0..N-1; Jt_i its leg Jacobian, core.statics)

    the change of ``leg_forces(config, T, external=[0, .., E])`` (linear in E).

    Args:
        T_base_plate: (N + 1, 4, 4) the measured plate poses.
    Returns:
        (6N, 6): flat-order leg forces (N) per wrench component [moment about the base
        origin (N m); force (N)], base frame. numpy.linalg.LinAlgError if singular.
    """
    J = leg_jacobian(*leg_joints(config, T_base_plate))
    return -np.linalg.inv(J).reshape(-1, 6)


def fit_end_effector_load(
    load_map: np.ndarray, residual: np.ndarray, noise_std: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The end-effector wrench E best explaining the residuals, weighted by the noise:

        E = argmin sum_i ((r_i - (A E)_i) / sigma_i)^2      (A = ``load_map``)

    Args:
        load_map: (M, 6) from :func:`end_effector_load_map`.
        residual: (M,) N; NaN entries are left out of the fit.
        noise_std: (M,) N, > 0.
    Returns:
        (E (6,) [N m, N] base frame, post-fit residual r - A E (M,) N, NaN where r is).
    """
    r = np.asarray(residual, dtype=float)
    ok = np.isfinite(r)
    w = 1.0 / np.asarray(noise_std, dtype=float)[ok]
    E = np.linalg.lstsq(load_map[ok] * w[:, None], r[ok] * w, rcond=None)[0]
    return E, r - load_map @ E


class LoadCellMonitor:
    """The discrepancy monitor's state over a stream (module docstring).

    Args:
        config: the robot (its geometry for the end-effector fit, its gravity to read a
            force as a mass; the payload is not used).
        names: the M joint names, for the messages.
    """

    def __init__(self, config: AssemblerConfig, names: Sequence[str]) -> None:
        m = len(names)
        self.config = config
        self.names = list(names)
        self._run_start = np.full(m, np.nan)  # s: last sample at or under the threshold
        self._value = np.full(m, np.nan)  # N: reading at the last change
        self._changed = np.full(m, np.nan)  # s: when it last changed
        self._nonfinite = np.zeros(m, dtype=int)
        self._times = np.full(HISTORY, np.nan)
        self._residuals = np.full((HISTORY, m), np.nan)
        self._next = 0

    def update(
        self,
        t: float,
        T_base_plate: np.ndarray,
        residual: np.ndarray,
        reading: np.ndarray,
        model: np.ndarray,
        settings: MonitorSettings,
    ) -> LoadCellReport:
        """Take one sample and report on it.

        Args:
            t: s, the sample's time (increasing).
            T_base_plate: (N + 1, 4, 4) the measured plate poses.
            residual: (M,) N, (reading - offset) - model; NaN for a leg without a reading.
            reading: (M,) N, raw readings (NaN where none).
            model: (M,) N, the model's forces at the measured pose.
        """
        r, reading, model = (np.asarray(a, dtype=float) for a in (residual, reading, model))
        finite = np.isfinite(r) & np.isfinite(reading)
        self._nonfinite += ~finite
        threshold = settings.threshold
        above = finite & (np.abs(r) > threshold)
        self._run_start[finite & (~above | np.isnan(self._run_start))] = t
        changed = finite & ~(np.abs(reading - self._value) < CHANGE)  # NaN: first reading
        self._value[changed], self._changed[changed] = reading[changed], t
        self._times[self._next], self._residuals[self._next] = t, r
        self._next = (self._next + 1) % HISTORY

        run = t - self._run_start
        unchanged = t - self._changed
        held = above & (run > settings.hold_time)
        dead = finite & (np.abs(reading) < DEAD_READING) & (np.abs(model) > threshold)
        dead &= held | (unchanged > settings.hold_time)
        stuck = finite & ~dead & (unchanged >= settings.stuck_time)
        stuck &= settings.noise_std > WIRE_RESOLUTION  # noise that should move the reading
        offset = held & ~dead & ~stuck
        end_effector = None
        if offset.any():
            # the mean over the last hold_time (the noise averaged down); the faults already
            # named stay out of the fit
            recent = self._residuals[self._times > t - settings.hold_time]
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a leg without readings
                mean = np.nanmean(recent, axis=0)
            end_effector = self._end_effector(
                T_base_plate, np.where(dead | stuck, np.nan, mean), settings
            )
            if end_effector is not None:
                offset = np.zeros_like(offset)
        s = settings
        # class, legs, (text, value, error at once) of leg k
        named: list[tuple[str, np.ndarray, Callable[[int], tuple[str, float, bool]]]] = [
            (
                "dead",
                dead,
                lambda k: (
                    f"dead (reads 0.000 N, model {model[k]:.1f} N)",
                    model[k],
                    abs(model[k]) > s.error_level[k],
                ),
            ),
            (
                "stuck",
                stuck,
                lambda k: (
                    f"stuck at {reading[k]:.3f} N for {unchanged[k]:.1f} s",
                    reading[k],
                    False,
                ),
            ),
        ]
        flags = [
            _flag(k, kind, self.names[k], *describe(k), unchanged[k], s)
            for kind, legs, describe in named
            for k in np.flatnonzero(legs).tolist()
        ]
        if offset.any():
            flags += self._offsets(t, np.flatnonzero(offset), run, settings)
        flags.sort(key=lambda f: f.leg)
        return self._report(r, finite, flags, end_effector, settings)

    def _end_effector(
        self, T_base_plate: np.ndarray, r: np.ndarray, s: MonitorSettings
    ) -> np.ndarray | None:
        """The fitted end-effector wrench when it leaves every finite leg of ``r`` under its
        threshold, else None (also for singular statics)."""
        try:
            load_map = end_effector_load_map(self.config, T_base_plate)
        except np.linalg.LinAlgError:
            return None
        E, post = fit_end_effector_load(load_map, r, s.noise_std)
        ok = np.isfinite(post)
        return E if np.all(np.abs(post[ok]) <= s.threshold[ok]) else None

    def _offsets(
        self, t: float, legs: np.ndarray, run: np.ndarray, s: MonitorSettings
    ) -> list[LegFlag]:
        """Offset or drifting flags of ``legs``: mean and slope of each one's residual over
        its flagged run (at most drift_window)."""
        times, res = self._times[:, None], self._residuals[:, legs]
        start = np.maximum(t - run[legs], t - s.drift_window)
        use = (times > start[None, :]) & np.isfinite(res)
        n = use.sum(axis=0)
        tc = np.where(use, times - t, 0.0)  # about t: keeps epoch seconds out of the squares
        t_mean = tc.sum(axis=0) / n
        r_mean = np.where(use, res, 0.0).sum(axis=0) / n
        dt = np.where(use, tc - t_mean, 0.0)
        s_tt = (dt**2).sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = (dt * np.where(use, res - r_mean, 0.0)).sum(axis=0) / s_tt
            stderr = s.noise_std[legs] / np.sqrt(s_tt)
            misfit = np.where(use, res - r_mean - slope * dt, 0.0)
            rms = np.sqrt((misfit**2).sum(axis=0) / np.maximum(n - 2, 1))
        drifting = (n >= MIN_FIT_SAMPLES) & (np.abs(slope) > s.drift_rate)
        drifting &= np.abs(slope) > DRIFT_SIGMAS * stderr
        drifting &= rms <= LINE_FIT_SIGMAS * s.noise_std[legs]  # a line, not a step in the run
        out = []
        for i, k in enumerate(legs.tolist()):
            big = abs(r_mean[i]) > s.error_level[k]
            if drifting[i]:
                text, value = f"drifting {slope[i]:+.1f} N/s", slope[i]
            else:
                text, value = (
                    f"offset {r_mean[i]:+.1f} N for {run[k]:.1f} s "
                    f"(threshold {s.threshold[k]:.1f} N)",
                    r_mean[i],
                )
            kind = "drifting" if drifting[i] else "offset"
            out.append(_flag(k, kind, self.names[k], text, float(value), big, run[k], s))
        return out

    def _report(
        self,
        r: np.ndarray,
        finite: np.ndarray,
        flags: list[LegFlag],
        end_effector: np.ndarray | None,
        s: MonitorSettings,
    ) -> LoadCellReport:
        if finite.any():
            worst = int(np.nanargmax(np.where(finite, np.abs(r), np.nan)))
            peak = float(abs(r[worst]))
        else:
            worst, peak = -1, float("nan")
        parts = [f.text for f in flags]
        level = max((LEVELS.index(f.level) for f in flags), default=0)
        if end_effector is not None:
            force = end_effector[3:]
            g = self.config.gravity
            mass = float(force @ g / (g @ g))
            parts.insert(
                0,
                f"end effector: residuals fit an external load of {np.linalg.norm(force):.1f} N "
                f"({mass:.2f} kg if it is weight) on the end effector: payload mismatch or a "
                "steady contact; identify the payload",
            )
            level = max(level, LEVELS.index("warn"))
        if parts:
            message = "; ".join(parts)
        elif worst < 0:
            message = "no finite load-cell reading"
        elif peak > s.threshold[worst]:  # above, but not for hold_time yet
            message = (
                f"no load cell flagged yet: max |residual| {peak:.2f} N at "
                f"{self.names[worst]} is above its threshold {s.threshold[worst]:.2f} N for "
                f"less than {s.hold_time:g} s"
            )
        else:
            message = (
                f"{int(finite.sum())} load cells agree with the model: max |residual| "
                f"{peak:.2f} N at {self.names[worst]} (threshold {s.threshold[worst]:.2f} N)"
            )
        return LoadCellReport(
            LEVELS[level],
            message,
            tuple(flags),
            end_effector,
            peak,
            worst,
            self._nonfinite.copy(),
        )


def _flag(
    k: int,
    kind: str,
    name: str,
    text: str,
    value: float,
    big: bool,
    duration: float,
    s: MonitorSettings,
) -> LegFlag:
    """A flag, ``error`` when ``big`` or flagged for longer than error_time."""
    level = "error" if big or duration > s.error_time else "warn"
    return LegFlag(k, kind, level, f"{name}: {text}", float(value), float(duration))
