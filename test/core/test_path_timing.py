"""Time parameterisation of leg-space paths (assembler_ros.core.path_timing).

Property checks on random smooth paths, random walks and straight lines: the waypoint
times, the Hermite spline through them and its velocity / acceleration against the
limits, sampled densely and independently of ``segment_peaks``.
"""

import math

import numpy as np
import pytest

from assembler_ros.core.path_timing import TimingError, hermite, segment_peaks, time_parameterise
from assembler_ros.core.trajectory import WAYPOINT_SPACING

N_LEGS = 24  # 4 SPs x 6 legs
L_MIN, L_MAX = 0.38044, 0.580434  # m, the config's leg range (paths are drawn inside it)
#: (v_max m/s, a_max m/s^2): the config's defaults and two other actuators.
LIMITS = [(0.025, 0.1), (0.05, 0.5), (0.01, 0.02)]
N_PATHS = 4  # random paths per kind and limit pair
SAMPLES_PER_SEGMENT = 20  # dense check of the limits
VERY_DENSE = 2001  # samples per segment when comparing with segment_peaks' exact maxima

LIMIT_RTOL = 1e-9  # relative: sampled |v|, |a| may exceed the limit by float rounding only
PEAK_SAMPLE_RTOL = 1e-9  # relative: a sample may exceed the exact segment peak by rounding only
PEAK_RTOL = 1e-3  # relative: exact peak vs the max of VERY_DENSE samples (vertex between samples)
POSITION_TOL = 1e-12  # m: the spline reproduces a waypoint up to float rounding
END_VELOCITY_TOL = 1e-12  # m/s: the spline is at rest at both ends
MONOTONE_TOL = 1e-12  # m: a leg may leave its waypoints' range by float rounding only
IN_SEGMENT = (
    1.0 - 1e-12
)  # fraction: last sample kept inside its segment (acceleration jumps at knots)
#: s, per v_max / a_max: slack over the time-optimal trapezoid d / v_max + v_max / a_max for a
#: straight line at the planner's waypoint spacing. A cubic Hermite segment ramps its
#: velocity with a non-constant acceleration, so the first and last few segments take
#: longer than a bang-bang ramp; measured excess is ~1.6 v_max / a_max.
STRAIGHT_LINE_SLACK = 2.0


# --- path generators ---------------------------------------------------------------


def smooth_path(rng, k):
    """(k, 24): a few random sinusoids per leg, inside [L_MIN, L_MAX]."""
    s = np.linspace(0.0, 1.0, k)[:, None]
    mid = 0.5 * (L_MIN + L_MAX)
    half = 0.5 * (L_MAX - L_MIN)
    out = np.zeros((k, N_LEGS))
    for _ in range(3):
        freq = rng.uniform(0.2, 2.0, N_LEGS)
        phase = rng.uniform(0.0, 2 * np.pi, N_LEGS)
        out += rng.uniform(0.0, 1.0, N_LEGS) * np.sin(2 * np.pi * freq * s + phase)
    out /= max(1.0, float(np.max(np.abs(out))))
    return mid + 0.9 * half * out


def random_walk(rng, k):
    """(k, 24): steps of up to WAYPOINT_SPACING (some legs idle), clipped to [L_MIN, L_MAX]."""
    steps = rng.uniform(-WAYPOINT_SPACING, WAYPOINT_SPACING, (k - 1, N_LEGS))
    steps *= rng.random((k - 1, N_LEGS)) < 0.7  # idle legs and, rarely, idle waypoints
    steps[rng.integers(k - 1)] = 0.0  # at least one waypoint with no motion at all
    start = rng.uniform(L_MIN, L_MAX, N_LEGS)
    return np.clip(
        start + np.concatenate([np.zeros((1, N_LEGS)), np.cumsum(steps, axis=0)]), L_MIN, L_MAX
    )


def straight_line(rng, d, spacing):
    """(K, 24): a straight move in which the largest leg change is d, waypoints <= spacing
    apart."""
    k = max(2, math.ceil(d / spacing) + 1)
    direction = rng.uniform(-1.0, 1.0, N_LEGS)
    direction *= d / np.max(np.abs(direction))
    start = rng.uniform(L_MIN - np.minimum(direction, 0.0), L_MAX - np.maximum(direction, 0.0))
    return start + np.linspace(0.0, 1.0, k)[:, None] * direction


def random_paths():
    """(id, positions) for every kind, a fixed seed each."""
    rng = np.random.default_rng(20240604)
    out = []
    for n in range(N_PATHS):
        out.append((f"smooth{n}", smooth_path(rng, int(rng.integers(3, 60)))))
        out.append((f"walk{n}", random_walk(rng, int(rng.integers(3, 80)))))
        out.append((f"line{n}", straight_line(rng, rng.uniform(0.001, 0.15), WAYPOINT_SPACING)))
    out.append(("two_points", straight_line(rng, 0.02, 1.0)))  # a single segment
    return out


PATHS = random_paths()
CASES = [pytest.param(p, v, a, id=f"{name}-v{v}-a{a}") for name, p in PATHS for v, a in LIMITS]


def segment_samples(spline, n, nu):
    """(K-1, n, M) derivative ``nu`` sampled on each segment, every sample inside its segment."""
    x = spline.x
    u = np.linspace(0.0, IN_SEGMENT, n)
    t = x[:-1, None] + np.diff(x)[:, None] * u[None, :]
    t = np.minimum(
        t, np.nextafter(x[1:], -np.inf)[:, None]
    )  # rounding must not reach the next knot
    return spline(t.ravel(), nu).reshape(len(x) - 1, n, -1)


# --- times, waypoints, ends ----------------------------------------------------------


@pytest.mark.parametrize("positions, v_max, a_max", CASES)
def test_times_strictly_increasing_from_zero(positions, v_max, a_max):
    timing = time_parameterise(positions, v_max, a_max)
    assert timing.times.shape == (len(positions),)
    assert timing.times[0] == 0.0
    assert np.all(np.diff(timing.times) > 0)
    assert timing.duration == timing.times[-1]


@pytest.mark.parametrize("positions, v_max, a_max", CASES)
def test_spline_passes_through_waypoints_at_rest_at_the_ends(positions, v_max, a_max):
    timing = time_parameterise(positions, v_max, a_max)
    spline = hermite(timing.times, positions)
    np.testing.assert_allclose(spline(timing.times), positions, rtol=0, atol=POSITION_TOL)
    ends = spline(timing.times[[0, -1]], 1)
    np.testing.assert_allclose(ends, 0.0, rtol=0, atol=END_VELOCITY_TOL)
    # The reported waypoint velocities are the spline's (what a JointTrajectory carries).
    np.testing.assert_allclose(
        timing.velocities, spline(timing.times, 1), rtol=0, atol=END_VELOCITY_TOL
    )
    np.testing.assert_allclose(timing.velocities[[0, -1]], 0.0, rtol=0, atol=END_VELOCITY_TOL)


# --- limits --------------------------------------------------------------------------


@pytest.mark.parametrize("positions, v_max, a_max", CASES)
def test_dense_samples_within_limits(positions, v_max, a_max):
    timing = time_parameterise(positions, v_max, a_max)
    spline = hermite(timing.times, positions)
    vel = np.abs(segment_samples(spline, SAMPLES_PER_SEGMENT, 1))
    acc = np.abs(segment_samples(spline, SAMPLES_PER_SEGMENT, 2))
    assert vel.max() <= v_max * (1 + LIMIT_RTOL)
    assert acc.max() <= a_max * (1 + LIMIT_RTOL)
    assert timing.peak_velocity <= v_max * (1 + LIMIT_RTOL)
    assert timing.peak_acceleration <= a_max * (1 + LIMIT_RTOL)


@pytest.mark.parametrize("positions, v_max, a_max", CASES)
def test_segment_peaks_are_the_exact_maxima(positions, v_max, a_max):
    timing = time_parameterise(positions, v_max, a_max)
    spline = hermite(timing.times, positions)
    peak_v, peak_a = segment_peaks(spline)
    assert peak_v.shape == peak_a.shape == (len(positions) - 1,)
    dense_v = np.abs(segment_samples(spline, VERY_DENSE, 1)).max(axis=(1, 2))
    dense_a = np.abs(segment_samples(spline, VERY_DENSE, 2)).max(axis=(1, 2))
    for peak, dense, scale in ((peak_v, dense_v, v_max), (peak_a, dense_a, a_max)):
        floor = PEAK_SAMPLE_RTOL * scale  # segments with no motion have a zero peak
        assert np.all(dense <= peak * (1 + PEAK_SAMPLE_RTOL) + floor)
        assert np.all(peak <= dense * (1 + PEAK_RTOL) + floor)
    assert timing.peak_velocity == pytest.approx(peak_v.max(), rel=1e-12)
    assert timing.peak_acceleration == pytest.approx(peak_a.max(), rel=1e-12)


def test_segment_peaks_on_unstretched_times_see_violations():
    """segment_peaks also measures splines that break the limits (it is what stretching reads)."""
    rng = np.random.default_rng(7)
    positions = smooth_path(rng, 30)
    spline = hermite(np.linspace(0.0, 0.5, 30), positions)  # far too fast
    peak_v, peak_a = segment_peaks(spline)
    dense_v = np.abs(segment_samples(spline, VERY_DENSE, 1)).max(axis=(1, 2))
    dense_a = np.abs(segment_samples(spline, VERY_DENSE, 2)).max(axis=(1, 2))
    np.testing.assert_allclose(peak_v, dense_v, rtol=PEAK_RTOL)
    np.testing.assert_allclose(peak_a, dense_a, rtol=PEAK_RTOL)


# --- monotone segments ---------------------------------------------------------------


@pytest.mark.parametrize("positions, v_max, a_max", CASES)
def test_each_leg_stays_between_its_two_waypoints(positions, v_max, a_max):
    timing = time_parameterise(positions, v_max, a_max)
    spline = hermite(timing.times, positions)
    q = segment_samples(spline, SAMPLES_PER_SEGMENT, 0)  # (K-1, n, M)
    lo = np.minimum(positions[:-1], positions[1:])[:, None, :]
    hi = np.maximum(positions[:-1], positions[1:])[:, None, :]
    assert np.all(q >= lo - MONOTONE_TOL)
    assert np.all(q <= hi + MONOTONE_TOL)
    # Hence a path inside the leg range stays inside it.
    assert q.min() >= L_MIN - MONOTONE_TOL and q.max() <= L_MAX + MONOTONE_TOL


# --- straight lines ------------------------------------------------------------------


STRAIGHT_DISTANCES = [0.001, 0.004, 0.0125, 0.05, 0.19]  # m: below and above v_max^2 / a_max


def line_duration_bounds(d, v_max, a_max):
    """(lower, upper) s: the velocity bound, and the trapezoid time plus the stated slack."""
    return d / v_max, d / v_max + (1.0 + STRAIGHT_LINE_SLACK) * v_max / a_max


@pytest.mark.parametrize("v_max, a_max", LIMITS)
@pytest.mark.parametrize("d", STRAIGHT_DISTANCES)
def test_straight_line_duration(d, v_max, a_max):
    rng = np.random.default_rng(11)
    positions = straight_line(rng, d, WAYPOINT_SPACING)
    lower, upper = line_duration_bounds(d, v_max, a_max)
    duration = time_parameterise(positions, v_max, a_max).duration
    assert lower <= duration <= upper


@pytest.mark.xfail(
    strict=True,
    reason="known limitation: the stretch loop slows dense paths "
    "(1 mm spacing runs a 0.19 m line at ~1/2 of v_max); the planner uses 5 mm",
)
def test_straight_line_duration_does_not_depend_on_waypoint_density(config):
    rng = np.random.default_rng(11)
    d, v_max, a_max = 0.19, config.velocity_max, config.acceleration_max
    positions = straight_line(rng, d, 0.001)
    assert (
        time_parameterise(positions, v_max, a_max).duration
        <= line_duration_bounds(d, v_max, a_max)[1]
    )


# --- degenerate input ----------------------------------------------------------------


def test_single_waypoint_takes_no_time():
    positions = np.random.default_rng(3).uniform(L_MIN, L_MAX, (1, N_LEGS))
    timing = time_parameterise(positions, 0.025, 0.1)
    assert timing.duration == 0.0
    np.testing.assert_array_equal(timing.times, [0.0])
    assert timing.velocities.shape == (1, N_LEGS)
    assert np.all(timing.velocities == 0.0)


@pytest.mark.parametrize(
    "v_max, a_max",
    [
        (0.0, 0.1),
        (-0.025, 0.1),
        (0.025, 0.0),
        (0.025, -1.0),
        (float("nan"), 0.1),
        (0.025, float("nan")),
    ],
)
def test_non_positive_limits_rejected(v_max, a_max):
    positions = straight_line(np.random.default_rng(5), 0.01, WAYPOINT_SPACING)
    with pytest.raises(TimingError):
        time_parameterise(positions, v_max, a_max)


def test_hermite_needs_two_waypoints():
    with pytest.raises(ValueError):
        hermite(np.zeros(1), np.zeros((1, N_LEGS)))
