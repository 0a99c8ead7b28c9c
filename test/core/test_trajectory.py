"""Paths of stacks (assembler_ros.core.trajectory): interpolation, path_through and the
paper's path metrics (5.3), checked against independent numpy computations."""

import dataclasses
import math

import numpy as np
import pytest

from assembler_ros.core import datasets
from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.trajectory import (
    BEHAVED_TOL,
    WAYPOINT_SPACING,
    WaypointPath,
    interpolate_legs,
    interpolate_sp_poses,
    motion_energy,
    path_metrics,
    path_through,
    plate_distance,
)
from assembler_ros.core.transforms import matrix_to_rotvec, rotation_angle, taa_to_transform

SPACING_TOL = 1e-12  # m: a waypoint step may exceed the spacing by float rounding only
FK_LENGTH_TOL = 1e-9  # m: FK / N1 reproduce the interpolated lengths (N1_TOL)
GEODESIC_POS_TOL = 1e-12  # m: interpolated SP translations are linear up to rounding
GEODESIC_ROT_TOL = 1e-9  # rad: rotation angle fractions, after a rotvec round trip
ENERGY_RTOL = 1e-12  # relative: motion_energy vs the analytic sum, same arithmetic up to order
ENERGY_NOISE = 1e-9  # J: "free" motions may cost float noise (1e-16 m length changes x 100 N)
UNMOVED_TOL = 1e-12  # m: leg length change of an SP whose relative pose did not change
# relative: virtual work of a 1 mm lift vs weight x dz (first-order exact; measured 3e-8)
LIFT_RTOL = 1e-6
SCALE_RTOL = 1e-9  # relative: statics are linear in gravity
RAISE = 0.001  # m: SP 0's top plate lifted for the energy checks
N_RANDOM = 3  # random stack pairs
DATASET_SEED = 3


@pytest.fixture(scope="module")
def dataset_pairs(config):
    stacks, _ = datasets.generate(config, "uniform", 6, DATASET_SEED)
    return [(stacks[k][1], stacks[k + 1][1]) for k in range(0, 6, 2)]


def random_pairs(random_valid_stack):
    rng = np.random.default_rng(101)
    return [(random_valid_stack(rng), random_valid_stack(rng)) for _ in range(N_RANDOM)]


def raised(config, plates, dz=RAISE):
    """The stack with SP 0's top plate (and so everything above it) lifted by dz."""
    rel = decompose(plates)
    rel[0][2, 3] += dz
    return compose(rel)


def scaled_gravity(config, k):
    return config.replace(gravity=k * np.asarray(config.gravity))


# --- interpolate_legs ----------------------------------------------------------------


def check_leg_interpolation(config, T_from, T_to, spacing):
    seg = interpolate_legs(config, T_from, T_to, spacing)
    assert seg.failed_at is None
    l_from, l_to = chain_leg_lengths(config, T_from), chain_leg_lengths(config, T_to)
    steps = len(seg.plates)
    largest = float(np.max(np.abs(l_to - l_from)))
    assert steps == max(
        1, math.ceil(largest / spacing)
    )  # the fewest waypoints that keep the spacing
    np.testing.assert_array_equal(seg.plates[-1], T_to)  # the target itself, not an FK answer
    lengths = np.array([chain_leg_lengths(config, p) for p in seg.plates])
    for s, got in enumerate(lengths, start=1):
        expected = l_from + (l_to - l_from) * (s / steps)
        np.testing.assert_allclose(got, expected, rtol=0, atol=FK_LENGTH_TOL)
    if seg.fallbacks == 0:
        chain = np.concatenate([l_from[None], lengths])
        assert np.max(np.abs(np.diff(chain, axis=0))) <= spacing + SPACING_TOL
    for p in seg.plates:  # every waypoint is a stack on the base
        np.testing.assert_allclose(p[0], np.eye(4), rtol=0, atol=0)
    return seg


@pytest.mark.parametrize("spacing", [WAYPOINT_SPACING, 0.002])
def test_interpolate_legs_random_valid_stacks(config, random_valid_stack, spacing):
    for T_from, T_to in random_pairs(random_valid_stack):
        seg = check_leg_interpolation(config, T_from, T_to, spacing)
        assert seg.fallbacks == 0  # near rest, Newton-Raphson always converges


def test_interpolate_legs_dataset_stacks(config, dataset_pairs):
    for T_from, T_to in dataset_pairs:
        check_leg_interpolation(config, T_from, T_to, WAYPOINT_SPACING)


def test_interpolate_legs_identical_stacks_gives_the_target(config, random_valid_stack):
    T = random_valid_stack(np.random.default_rng(5))
    seg = interpolate_legs(config, T, T.copy())
    assert len(seg.plates) == 1 and seg.fallbacks == 0 and seg.failed_at is None
    np.testing.assert_array_equal(seg.plates[0], T)


# --- interpolate_sp_poses ------------------------------------------------------------


@pytest.mark.parametrize("source", ["random", "dataset"])
def test_interpolate_sp_poses_on_the_geodesic(config, random_valid_stack, dataset_pairs, source):
    pairs = random_pairs(random_valid_stack) if source == "random" else dataset_pairs
    for T_from, T_to in pairs:
        seg = interpolate_sp_poses(config, T_from, T_to)
        steps = len(seg.plates)
        l_from, l_to = chain_leg_lengths(config, T_from), chain_leg_lengths(config, T_to)
        assert steps == max(1, math.ceil(float(np.max(np.abs(l_to - l_from))) / WAYPOINT_SPACING))
        assert seg.fallbacks == 0 and seg.failed_at is None
        np.testing.assert_array_equal(seg.plates[-1], T_to)
        rel_a, rel_b = decompose(T_from), decompose(T_to)
        for s, plates in enumerate(seg.plates[:-1], start=1):
            u = s / steps
            for a, b, r in zip(rel_a, rel_b, decompose(plates)):
                np.testing.assert_allclose(
                    r[:3, 3], (1 - u) * a[:3, 3] + u * b[:3, 3], rtol=0, atol=GEODESIC_POS_TOL
                )
                total = rotation_angle(a[:3, :3].T @ b[:3, :3])
                assert total < np.pi - 1e-3  # the geodesic is unique
                from_a = rotation_angle(a[:3, :3].T @ r[:3, :3])
                to_b = rotation_angle(r[:3, :3].T @ b[:3, :3])
                assert from_a == pytest.approx(u * total, abs=GEODESIC_ROT_TOL)
                assert to_b == pytest.approx((1 - u) * total, abs=GEODESIC_ROT_TOL)
                if total > 1e-6:  # the same axis as the whole rotation
                    w_ab, w_ar = (
                        matrix_to_rotvec(a[:3, :3].T @ b[:3, :3]),
                        matrix_to_rotvec(a[:3, :3].T @ r[:3, :3]),
                    )
                    np.testing.assert_allclose(w_ar, u * w_ab, rtol=0, atol=GEODESIC_ROT_TOL)


# --- path_through --------------------------------------------------------------------


def test_path_through_marks_a_missed_goal_on_the_last_waypoint(config, random_valid_stack):
    rng = np.random.default_rng(21)
    A, B = random_valid_stack(rng), random_valid_stack(rng)
    met, _, broken, _ = path_through(config, [A, B], B[-1])
    assert broken is None and met.valid and met.first_invalid() is None
    miss = B[-1].copy()
    miss[2, 3] += 0.01  # the goal 1 cm above where the path ends
    path, fallbacks, broken, _ = path_through(config, [A, B], miss)
    assert broken is None and fallbacks == 0
    assert not path.valid
    assert path.first_invalid() == len(path.reports) - 1
    assert all(r.valid for r in path.reports[:-1])  # interior waypoints are not checked against it
    assert {v.constraint for v in path.reports[-1].violations} == {"end_effector_position"}
    np.testing.assert_array_equal(path.plates[0], A)
    np.testing.assert_array_equal(path.plates[-1], B)


def test_path_through_several_poses(config, random_valid_stack):
    rng = np.random.default_rng(22)
    poses = [random_valid_stack(rng) for _ in range(3)]
    path, _, broken, _ = path_through(config, poses)
    assert broken is None and path.valid
    for T in poses:  # every given pose is a waypoint
        assert any(np.array_equal(T, p) for p in path.plates)
    steps = np.abs(np.diff(path.leg_lengths.reshape(len(path.reports), -1), axis=0))
    assert steps.max() <= WAYPOINT_SPACING + SPACING_TOL
    assert path.plates.shape == (len(path.reports), config.num_sps + 1, 4, 4)
    assert (
        path.leg_forces.shape == path.leg_lengths.shape == (len(path.reports), config.num_sps, 6)
    )


def _spoiling(limit):
    """An interpolator (the legs one) whose waypoints turn invalid on pairs whose legs move
    more than ``limit`` m: a stand-in for a non-convex valid set between two poses."""

    def interpolate(config, T_from, T_to, spacing):
        seg = interpolate_legs(config, T_from, T_to, spacing)
        far = (
            np.max(np.abs(chain_leg_lengths(config, T_to) - chain_leg_lengths(config, T_from)))
            > limit
        )
        if far and len(seg.plates) > 1:
            bad = seg.plates[0].copy()
            bad[1, 2, 3] += 1.0  # plate 1 a metre up: legs out of range
            return dataclasses.replace(seg, plates=[bad] + seg.plates[1:])
        return seg

    return interpolate


def _midpoint(config):
    """A bridge: the SP-pose geodesic's middle waypoint (valid between two nearby valid stacks)."""

    def bridge(T_from, T_to):
        plates = interpolate_sp_poses(config, T_from, T_to, WAYPOINT_SPACING).plates
        return plates[len(plates) // 2 - 1] if len(plates) > 1 else None

    return bridge


def test_path_through_bridges_a_pair_no_interpolation_joins(config, random_valid_stack):
    rng = np.random.default_rng(23)
    A, B = random_valid_stack(rng), random_valid_stack(rng)
    reach = float(np.max(np.abs(chain_leg_lengths(config, B) - chain_leg_lengths(config, A))))
    spoiled = (_spoiling(reach / 3),)
    unbridged, _, broken, joined = path_through(config, [A, B], interpolators=spoiled)
    assert broken is None and not unbridged.valid and len(joined) == 2
    path, _, broken, joined = path_through(
        config, [A, B], interpolators=spoiled, bridge=_midpoint(config)
    )
    assert broken is None and path.valid
    assert len(joined) > 2  # the bridges are planned poses of the path, in order, each a waypoint
    for T in joined:
        assert any(np.array_equal(T, p) for p in path.plates)
    np.testing.assert_array_equal(path.plates[-1], B)


def test_path_through_bridges_no_deeper_than_asked(config, random_valid_stack):
    rng = np.random.default_rng(24)
    A, B = random_valid_stack(rng), random_valid_stack(rng)
    calls = []

    def counting(T_from, T_to):
        calls.append(1)
        return _midpoint(config)(T_from, T_to)

    never = (_spoiling(0.0),)  # every pair spoiled: bridging cannot succeed
    path, _, _, joined = path_through(
        config, [A, B], interpolators=never, bridge=counting, bridge_depth=2
    )
    assert not path.valid and len(joined) == 2
    assert (
        len(calls) == 1 + 1
    )  # depth 2: the pair, then the first half (invalid, so not its sibling)


# --- path_metrics --------------------------------------------------------------------


@pytest.fixture(scope="module")
def gravity_reports(config):
    """Reports of the rest stack under gravity scaled by k: forces exactly k x the rest forces."""
    rest = config.rest_plates()
    base = evaluate(config, rest)
    out = {k: evaluate(scaled_gravity(config, k), rest) for k in (0.5, 1.0, 2.0, 3.0)}
    for k, r in out.items():  # the construction: statics are linear in g
        np.testing.assert_allclose(r.leg_forces, k * base.leg_forces, rtol=SCALE_RTOL)
    return out, base.max_force


def make_path(reports, ks):
    return WaypointPath(tuple(reports[k] for k in ks))


def test_path_metrics_behaved_and_force_valid(config, gravity_reports):
    reports, f1 = gravity_reports  # max force f1 at k = 1; k x f1 elsewhere
    roomy = config.replace(force_max=10 * f1)
    low = config.replace(force_max=1.5 * f1)  # between k = 1 and k = 2
    tiny = config.replace(force_max=0.25 * f1)  # below every waypoint

    bump = make_path(reports, (1.0, 3.0, 1.0))  # mid-path force above both ends
    m = path_metrics(roomy, bump)
    assert not m.behaved and m.force_valid  # under f_max everywhere
    assert m.max_force_mid == pytest.approx(3 * f1) and m.max_force_ends == pytest.approx(f1)
    assert m.max_force == pytest.approx(3 * f1)
    m = path_metrics(low, bump)
    assert not m.behaved and not m.force_valid  # over f_max mid-path, and not behaved

    dip = make_path(reports, (3.0, 1.0, 2.0))  # mid-path below the larger end
    m = path_metrics(low, dip)
    assert m.behaved and m.force_valid  # behaved with an excessive endpoint
    assert m.max_force_ends == pytest.approx(3 * f1) and m.max_force_mid == pytest.approx(f1)
    m = path_metrics(tiny, dip)
    assert m.behaved and m.force_valid  # every waypoint over f_max, still behaved: force-valid
    m = path_metrics(roomy, dip)
    assert m.behaved and m.force_valid

    rising = make_path(reports, (0.5, 1.0, 2.0, 2.0))  # mid equals an end: behaved
    m = path_metrics(low, rising)
    assert m.behaved and m.force_valid and m.valid

    two = make_path(reports, (3.0, 0.5))  # no interior waypoint
    m = path_metrics(tiny, two)
    assert m.max_force_mid == 0.0 and m.behaved and m.force_valid


def test_path_metrics_per_leg_reading(config, gravity_reports):
    """One leg rising mid-path above its own endpoint forces, the max force unchanged:
    behaved as the max force reads it, not per leg; gravity-scaled dips are both."""
    reports, f1 = gravity_reports
    end = reports[1.0]
    forces = np.abs(end.leg_forces)
    i, j = np.unravel_index(np.argmin(forces), forces.shape)  # the least-loaded leg
    raised = end.leg_forces.copy()
    raised[i, j] = np.sign(raised[i, j]) * 0.5 * (forces[i, j] + f1)  # still below f1
    mid = dataclasses.replace(end, leg_forces=raised)
    m = path_metrics(config, WaypointPath((end, mid, end)))
    assert m.behaved and m.force_valid
    assert not m.behaved_per_leg and m.force_valid_per_leg  # under f_max everywhere
    tiny = config.replace(force_max=0.25 * f1)
    m = path_metrics(tiny, WaypointPath((end, mid, end)))
    assert m.force_valid and not m.force_valid_per_leg  # excessive ends: needs behaved
    m = path_metrics(tiny, make_path(reports, (3.0, 1.0, 2.0)))
    assert m.behaved_per_leg and m.force_valid_per_leg


def test_path_metrics_behaved_tolerance(config, gravity_reports):
    reports, f1 = gravity_reports
    end = reports[1.0]
    just_over = dataclasses.replace(end, max_force=end.max_force + 0.5 * BEHAVED_TOL)
    clearly_over = dataclasses.replace(end, max_force=end.max_force + 10 * BEHAVED_TOL)
    assert path_metrics(config, WaypointPath((end, just_over, end))).behaved
    assert not path_metrics(config, WaypointPath((end, clearly_over, end))).behaved


def test_path_metrics_invalid_waypoint_is_not_force_valid(config, gravity_reports):
    reports, _ = gravity_reports
    rest = config.rest_plates()
    goal = rest[-1].copy()
    goal[0, 3] += 0.01
    invalid = evaluate(config, rest, goal)  # the rest stack misses this goal
    assert not invalid.valid
    m = path_metrics(config, WaypointPath((reports[1.0], reports[1.0], invalid)))
    assert not m.valid and not m.force_valid and m.behaved


# --- motion energy -------------------------------------------------------------------


def analytic_energy(a, b):
    """sum over legs of max(0, mean force x length change): a 2-waypoint path."""
    f = 0.5 * (a.leg_forces + b.leg_forces)
    dl = b.leg_lengths - a.leg_lengths
    return float(np.sum(np.maximum(0.0, f * dl)))


def test_motion_energy_compression(config):
    rest = config.rest_plates()
    a, b = evaluate(config, rest), evaluate(config, raised(config, rest))
    dl = b.leg_lengths - a.leg_lengths
    assert np.all(dl[0] > 0) and np.all(
        np.abs(dl[1:]) <= UNMOVED_TOL
    )  # SP 0 extends, others do not
    assert np.all(a.leg_forces > 0) and np.all(b.leg_forces > 0)  # all under compression
    expected = analytic_energy(a, b)
    assert motion_energy(WaypointPath((a, b))) == pytest.approx(expected, rel=ENERGY_RTOL)
    assert expected > 0
    # Contracting under compression is free.
    assert motion_energy(WaypointPath((b, a))) <= ENERGY_NOISE
    # Holding still costs nothing, and a round trip costs the extension only.
    assert motion_energy(WaypointPath((a, a))) == 0.0
    assert motion_energy(WaypointPath((a, b, a))) == pytest.approx(expected, rel=ENERGY_RTOL)


def test_motion_energy_tension(config):
    upside = scaled_gravity(config, -1.0)  # gravity pulling up: every leg in tension
    rest = config.rest_plates()
    a, b = evaluate(upside, rest), evaluate(upside, raised(upside, rest))
    assert np.all(a.leg_forces < 0) and np.all(b.leg_forces < 0)
    assert motion_energy(WaypointPath((a, b))) <= ENERGY_NOISE  # extending under tension is free
    expected = analytic_energy(b, a)  # contracting under tension costs |f| |dl|
    assert expected > 0
    assert motion_energy(WaypointPath((b, a))) == pytest.approx(expected, rel=ENERGY_RTOL)


def test_motion_energy_is_the_lift_work(config):
    """Virtual work: lifting SP 0's top plate by dz costs (weight SP 0 carries) x dz.

    SP 0 carries the payload, plates 1..N, every shaft and the motors of SPs 1..N-1
    (NOTES.md, statics); its own motors load the base.
    """
    n = config.num_sps
    carried = (
        config.payload_mass
        + float(np.sum(config.plate_masses[1:]))
        + 6 * n * config.shaft_mass
        + 6 * (n - 1) * config.motor_mass
    )
    weight = carried * float(np.linalg.norm(config.gravity))
    rest = config.rest_plates()
    a, b = evaluate(config, rest), evaluate(config, raised(config, rest))
    assert motion_energy(WaypointPath((a, b))) == pytest.approx(weight * RAISE, rel=LIFT_RTOL)


# --- plate_distance ------------------------------------------------------------------


def test_plate_distance(config, random_valid_stack):
    T = random_valid_stack(np.random.default_rng(31))
    assert plate_distance(T, T.copy()) == (0.0, 0.0)
    shifted = T.copy()
    shifted[1:, :3, 3] += [0.003, 0.0, 0.004]  # every plate above the base moved 5 mm
    dp, dr = plate_distance(T, shifted)
    assert dp == pytest.approx(0.005, abs=1e-15) and dr == 0.0
    turned = T.copy()
    turned[2, :3, :3] = turned[2, :3, :3] @ taa_to_transform([0, 0, 0, 0.0, 0.0, 0.3])[:3, :3]
    dp, dr = plate_distance(T, turned)
    assert dp == 0.0 and dr == pytest.approx(2 * math.sqrt(2) * math.sin(0.15), rel=1e-12)
    base_moved = T.copy()
    base_moved[0, :3, 3] += 1.0  # plate 0 is not counted (26)
    assert plate_distance(T, base_moved) == (0.0, 0.0)
