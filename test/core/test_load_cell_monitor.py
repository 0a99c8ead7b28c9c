"""The load-cell discrepancy monitor (assembler_ros.core.load_cell_monitor) on synthetic
streams: noise alone is never flagged; an offset step, a drift, a stuck and a dead cell are
each flagged after their hold and classified; a payload mismatch is one end-effector load,
not 24 leg faults, while a single-leg fault in any SP is named."""

import math

import numpy as np
import pytest

from assembler_ros.core.joints import joint_names
from assembler_ros.core.load_cell_monitor import (
    LoadCellMonitor,
    MonitorSettings,
    end_effector_load_map,
    fit_end_effector_load,
    noise_levels,
)
from assembler_ros.core.statics import leg_forces

NOISE = 0.2  # N, the simulated load cells' noise
RATE = 50.0  # Hz, the leg driver's joint states
NAMES = joint_names(4)
T0 = 1.7e9  # s, epoch stamps as the JointStates carry them
WIRE = 1e-3  # N, a reading's step on the CAN wire
SETTINGS = MonitorSettings(
    noise_std=np.full(24, NOISE),
    threshold_sigma=6.0,
    hold_time=0.3,
    error_sigma=100.0,
    error_time=5.0,
    drift_rate=0.5,
    drift_window=2.0,
    stuck_time=1.0,
)
# of a single-leg offset, what the end-effector fit leaves at least (0.47 over 50 random
# poses and every leg): offsets over 2.6 N at 6 x 0.2 N thresholds are always named
SINGLE_LEG_LEFT = 0.4
MAP_TOL = 1e-9  # N per unit wrench: the load map is leg_forces' own linear map
# kg: 5 standard errors of a mass read from the mean of hold_time's 15 samples of 24
# residuals of NOISE (the vertical force shared by 6 legs per SP: NOISE * 6 / sqrt(24 * 15) / g)
MASS_TOL = 0.035
RATE_TOL = 0.3  # N/s: a drift's slope over >= 1 s of samples of NOISE (about 3 std errors)
STEP_TOL = 0.3  # N: the mean of >= 15 samples of NOISE (more than 5 std errors)


class Stream:
    """Readings of the legs at one pose (model + noise, wire-rounded), with faults applied."""

    def __init__(self, config, plates, seed=0, true_config=None):
        self.config = config
        self.plates = plates
        self.model = leg_forces(config, plates).ravel()
        self.truth = leg_forces(true_config or config, plates).ravel()
        self.rng = np.random.default_rng(seed)
        self.monitor = LoadCellMonitor(config, NAMES)
        self.k = 0
        self.faults = []  # (start s, function(t since start, reading) -> reading)
        self.last = None

    def fault(self, at, f):
        self.faults.append((at, f))

    def run(self, duration, settings=SETTINGS):
        """Reports of ``duration`` s of samples."""
        reports = []
        for _ in range(int(round(duration * RATE))):
            t = self.k / RATE
            reading = self.truth + self.rng.normal(0.0, NOISE, 24)
            for at, f in self.faults:
                if t >= at:
                    reading = f(t - at, reading, self.last)
            reading = np.round(reading / WIRE) * WIRE
            self.last = reading
            reports.append(
                (
                    t,
                    self.monitor.update(
                        T0 + t, self.plates, reading - self.model, reading, self.model, settings
                    ),
                )
            )
            self.k += 1
        return reports


def first_flag(reports, leg):
    """(t, flag) of the first report flagging ``leg``, or None."""
    return next(((t, f) for t, r in reports for f in r.flags if f.leg == leg), None)


def step(leg, size):
    def f(dt, reading, last):
        reading = reading.copy()
        reading[leg] += size
        return reading

    return f


def test_noise_alone_is_never_flagged(config, random_valid_stack):
    rng = np.random.default_rng(1)
    for seed in range(3):
        s = Stream(config, random_valid_stack(rng), seed)
        reports = s.run(10.0)
        assert all(r.status == "ok" and not r.flags for _, r in reports)
        last = reports[-1][1]
        assert last.message.startswith("24 load cells agree with the model: max |residual| ")
        assert last.message.endswith("(threshold 1.20 N)") and last.end_effector is None


def test_an_offset_step_is_flagged_after_the_hold_naming_the_leg(config):
    s = Stream(config, config.rest_plates())
    s.fault(1.0, step(9, 10.0))  # sp1_leg3
    reports = s.run(7.0)
    t, flag = first_flag(reports, 9)
    assert SETTINGS.hold_time < t - 1.0 <= SETTINGS.hold_time + 1.5 / RATE
    assert flag.kind == "offset" and flag.level == "warn"
    assert abs(flag.value - 10.0) < STEP_TOL
    assert flag.text == (
        f"sp1_leg3: offset {flag.value:+.1f} N for {flag.duration:.1f} s (threshold 1.2 N)"
    )
    # every other leg stays quiet, and the flag stays, an error after error_time
    assert all({f.leg for f in r.flags} <= {9} for _, r in reports)
    t_error = next(t for t, r in reports if r.status == "error")
    # (the run counts from the last sample under the threshold, one period before the step)
    assert SETTINGS.error_time - 1.0 / RATE < t_error - 1.0 <= SETTINGS.error_time + 1.5 / RATE
    assert reports[-1][1].message.startswith("sp1_leg3: offset +")


def test_a_residual_above_threshold_for_less_than_the_hold_is_not_yet_a_flag(config):
    s = Stream(config, config.rest_plates())
    s.fault(1.0, step(9, 10.0))
    reports = [r for t, r in s.run(1.0 + 0.5 * SETTINGS.hold_time) if t >= 1.0]
    assert reports and all(r.status == "ok" and not r.flags for r in reports)
    assert reports[-1].message.startswith("no load cell flagged yet: max |residual| ")
    assert f"at sp1_leg3 is above its threshold 1.20 N for less than {SETTINGS.hold_time:g} s" in (
        reports[-1].message
    )


def test_a_large_offset_is_an_error_at_once(config):
    s = Stream(config, config.rest_plates())
    s.fault(0.5, step(3, -25.0))  # over error_sigma x NOISE = 20 N
    t, flag = first_flag(s.run(2.0), 3)
    assert flag.level == "error" and flag.kind == "offset"


def test_a_drift_is_classified_with_its_rate(config):
    s = Stream(config, config.rest_plates())
    s.fault(0.5, lambda dt, reading, last: reading + 2.1 * dt * (np.arange(24) == 17))
    reports = s.run(4.0)
    t, flag = first_flag(reports, 17)
    assert flag.kind in ("drifting", "offset")
    last = [f for f in reports[-1][1].flags if f.leg == 17][0]
    assert last.kind == "drifting" and abs(last.value - 2.1) < RATE_TOL
    assert last.text == f"sp2_leg5: drifting {last.value:+.1f} N/s"
    # classified as drifting from 1 s after its threshold crossing on
    crossing = 0.5 + SETTINGS.threshold[17] / 2.1
    later = [f for t, r in reports if t > crossing + 1.0 for f in r.flags if f.leg == 17]
    assert later and all(f.kind == "drifting" for f in later)


def test_an_offset_step_is_never_called_a_drift(config):
    for seed in range(5):
        s = Stream(config, config.rest_plates(), seed)
        s.fault(0.5, step(5, 5.0))
        flags = [f for _, r in s.run(4.0) for f in r.flags]
        assert flags and all(f.kind == "offset" for f in flags)


def test_a_second_step_within_a_flagged_run_is_no_drift(config):
    """A run holding two levels has a steep least-squares slope, but lies on no line."""
    s = Stream(config, config.rest_plates())
    s.fault(0.5, step(9, 5.0))
    s.fault(1.0, step(9, 5.0))
    flags = [f for _, r in s.run(3.0) for f in r.flags]
    assert flags and all(f.kind == "offset" for f in flags)
    assert abs(flags[-1].value - 10.0) < STEP_TOL


def frozen(leg):
    def f(dt, reading, last):
        reading = reading.copy()
        if last is not None and dt > 0:
            reading[leg] = last[leg]
        return reading

    return f


def test_a_stuck_cell_is_flagged_after_stuck_time_though_its_residual_is_small(config):
    s = Stream(config, config.rest_plates())
    s.fault(1.0, frozen(2))
    reports = s.run(3.0)
    t, flag = first_flag(reports, 2)
    assert SETTINGS.stuck_time <= t - 1.0 <= SETTINGS.stuck_time + 1.5 / RATE
    assert flag.kind == "stuck" and flag.level == "warn"
    assert flag.text == f"sp0_leg2: stuck at {flag.value:.3f} N for {flag.duration:.1f} s"
    assert abs(flag.value - s.model[2]) < 5 * NOISE


def test_no_stuck_flag_without_noise_to_move_the_reading(config):
    """A noise level at the wire's resolution (a noiseless cell, e.g. a calibrated simulation
    without noise) reads the same value at rest: that is no fault."""
    quiet = MonitorSettings(**{**vars(SETTINGS), "noise_std": np.full(24, WIRE)})
    s = Stream(config, config.rest_plates())
    s.fault(0.0, lambda dt, reading, last: s.truth)
    assert all(not r.flags for _, r in s.run(3.0, quiet))


def test_a_dead_cell_reads_zero_and_is_named_dead(config):
    s = Stream(config, config.rest_plates())
    s.fault(1.0, lambda dt, reading, last: np.where(np.arange(24) == 7, 0.0, reading))
    reports = s.run(2.5)
    t, flag = first_flag(reports, 7)
    assert SETTINGS.hold_time <= t - 1.0 <= SETTINGS.hold_time + 1.5 / RATE
    assert flag.kind == "dead" and flag.level == "error"
    assert flag.text == f"sp1_leg1: dead (reads 0.000 N, model {s.model[7]:.1f} N)"
    assert all(f.kind == "dead" for _, r in reports for f in r.flags)  # never stuck or offset


def test_a_payload_mismatch_is_one_end_effector_load_not_leg_faults(config, random_valid_stack):
    rng = np.random.default_rng(2)
    heavier = config.replace(payload_mass=8.0)
    for seed in range(3):
        s = Stream(config, random_valid_stack(rng), seed, true_config=heavier)
        reports = s.run(1.0)
        last = reports[-1][1]
        assert last.status == "warn" and not last.flags and last.end_effector is not None
        force = last.end_effector[3:]
        mass = -force[2] / 9.81
        assert abs(mass - 3.0) < MASS_TOL
        assert last.message == (
            f"end effector: residuals fit an external load of {np.linalg.norm(force):.1f} N "
            f"({mass:.2f} kg if it is weight) on the end effector: payload mismatch or a "
            "steady contact; identify the payload"
        )
        assert all(not r.flags for _, r in reports)


@pytest.mark.parametrize("leg", [1, 9, 14, 22])
def test_a_single_leg_fault_in_any_sp_does_not_fit_an_end_effector_load(config, leg):
    s = Stream(config, config.rest_plates())
    s.fault(0.5, step(leg, 10.0))
    last = s.run(1.5)[-1][1]
    assert last.end_effector is None and [f.leg for f in last.flags] == [leg]


def test_no_single_leg_offset_fits_an_end_effector_load(config, random_valid_stack):
    """Every leg at a few poses: the fit leaves over SINGLE_LEG_LEFT of a one-leg offset on
    some leg, so an offset over threshold / SINGLE_LEG_LEFT is named, never read as a load."""
    rng = np.random.default_rng(5)
    for plates in [config.rest_plates()] + [random_valid_stack(rng) for _ in range(5)]:
        A = end_effector_load_map(config, plates)
        for leg in range(24):
            r = np.zeros(24)
            r[leg] = 10.0
            _, post = fit_end_effector_load(A, r, np.full(24, NOISE))
            assert np.max(np.abs(post)) > SINGLE_LEG_LEFT * 10.0, (leg, np.max(np.abs(post)))


def test_non_finite_readings_are_counted_and_ignored(config):
    s = Stream(config, config.rest_plates())
    s.fault(0.5, lambda dt, reading, last: np.where(np.arange(24) == 11, np.nan, reading))
    reports = s.run(2.0)
    assert all(not r.flags for _, r in reports)
    assert reports[-1][1].nonfinite[11] == round(1.5 * RATE) and reports[-1][
        1
    ].nonfinite.sum() == (round(1.5 * RATE))
    assert reports[-1][1].message.startswith("23 load cells agree")


def test_the_load_map_is_leg_forces_under_an_end_effector_wrench(config, random_valid_stack):
    plates = random_valid_stack(np.random.default_rng(3))
    A = end_effector_load_map(config, plates)
    base = leg_forces(config, plates).ravel()
    for c in range(6):
        E = np.zeros((4, 6))
        E[3, c] = 1.0
        got = leg_forces(config, plates, external=E).ravel() - base
        assert np.max(np.abs(got - A[:, c])) < MAP_TOL


def test_the_fit_recovers_a_wrench_and_leaves_out_nan_legs(config, random_valid_stack):
    plates = random_valid_stack(np.random.default_rng(4))
    A = end_effector_load_map(config, plates)
    E = np.array([1.0, -2.0, 0.5, 10.0, -5.0, -29.4])
    r = A @ E
    r[4] = np.nan
    got, post = fit_end_effector_load(A, r, np.full(24, NOISE))
    np.testing.assert_allclose(got, E, atol=1e-9)
    assert np.isnan(post[4]) and np.nanmax(np.abs(post)) < 1e-9


def test_noise_levels_prefer_the_calibration_and_keep_the_wire_resolution():
    calibrated = np.full(24, 0.15)
    calibrated[3], calibrated[4] = np.nan, 0.0
    got = noise_levels(calibrated, 0.2)
    assert got[0] == 0.15 and got[3] == 0.2 and got[4] == WIRE
    assert np.all(noise_levels(np.full(24, math.nan), 0.2) == 0.2)
