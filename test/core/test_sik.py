"""SIK initialiser (assembler_ros.core.sik, NOTES.md "Initialisers")."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from assembler_ros.core.chain import decompose
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.kinematics import end_effector_error, leg_lengths
from assembler_ros.core.sik import (
    recursive_rotations,
    rescale_into_bounds,
    sik_init,
    spline_centres,
    translation_scale_interval,
)
from assembler_ros.core.transforms import make_transform, rotvec_to_matrix, taa_to_transform

PLATE_TOL = 1e-9  # m and rotation-matrix entries: plate poses of an exact construction
CENTRE_TOL = 1e-12  # m: spline end points are set from the inputs
SPACING_TOL = 1e-9  # m: a cubic through collinear, chord-parameterised points is linear
ROTATION_TOL = 1e-12  # rotation-matrix entries: averaging vs scipy slerp
LENGTH_TOL = 1e-9  # m: leg lengths at the ends of a scale interval sit on a bound
PARALLEL_TOL = 1e-12  # |p_hat x p_scaled_hat|: the rescaled translation keeps its direction
BEYOND_STEP = 1e-6  # relative step of s outside the returned interval
RECOURSE_MIN_EE_ERROR = 0.01  # m: rescaling legs from 0.59 m down to 0.58 m moves the EE by cm
N_RANDOM = 200  # random SP poses for the interval property
MODERATE_GOAL = np.array([0.2, 0.1, 1.9, 0.3, -0.2, 0.1])  # m and rad, TAA


def in_bounds(sp, T, tol=LENGTH_TOL):
    L = leg_lengths(sp, T)
    return bool(np.all(L >= sp.length_min - tol) and np.all(L <= sp.length_max + tol))


def scaled(T, s):
    return make_transform(T[:3, :3], s * T[:3, 3])


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


# --- the whole initialiser ------------------------------------------------------


def test_rest_goal_gives_rest_stack(config):
    h = float(config.rest_pose[2])
    result = sik_init(config, np.array([0.0, 0.0, config.num_sps * h, 0.0, 0.0, 0.0]))
    assert result.rescaled == ()
    assert result.unfixable == ()
    assert np.abs(result.T_base_plate - config.rest_plates()).max() < PLATE_TOL


def test_moderate_goal_is_valid(config):
    result = sik_init(config, MODERATE_GOAL)
    assert result.rescaled == () and result.unfixable == ()
    report = evaluate(config, result.T_base_plate, taa_to_transform(MODERATE_GOAL))
    assert report.valid, report.violations


def test_recourse_moves_end_effector_and_is_reported(config):
    # Straight up, every SP 0.62 m tall: every leg is longer than L_max.
    goal = np.array([0.0, 0.0, config.num_sps * 0.62, 0.0, 0.0, 0.0])
    T_goal = taa_to_transform(goal)
    result = sik_init(config, goal)
    assert len(result.rescaled) > 0
    assert result.unfixable == ()
    for i, T in enumerate(decompose(result.T_base_plate)):
        assert in_bounds(config.sp(i), T), i
    dp, _ = end_effector_error(result.T_base_plate[-1], T_goal)
    assert dp > RECOURSE_MIN_EE_ERROR
    report = evaluate(config, result.T_base_plate, T_goal)
    assert not report.valid
    assert "end_effector_position" in [v.constraint for v in report.violations]


# --- spline centres -------------------------------------------------------------


def test_spline_passes_through_base_and_goal(config):
    rng = np.random.default_rng(21)
    h = float(config.rest_pose[2])
    for n in (2, 3, 4, 6):
        for _ in range(10):
            goal = np.concatenate(
                [rng.uniform(-0.5, 0.5, 2), [rng.uniform(1.0, 2.5)], rng.uniform(-0.6, 0.6, 3)]
            )
            T_goal = taa_to_transform(goal)
            centres = spline_centres(n, h, T_goal)
            assert centres.shape == (n + 1, 3)
            np.testing.assert_allclose(centres[0], 0.0, rtol=0, atol=CENTRE_TOL)
            np.testing.assert_allclose(centres[-1], goal[:3], rtol=0, atol=CENTRE_TOL)


@pytest.mark.parametrize("n", [3, 4, 5])
@pytest.mark.parametrize("height", [1.5, 2.0277404, 2.4])
def test_vertical_goal_gives_evenly_spaced_centres(config, n, height):
    h = float(config.rest_pose[2])
    centres = spline_centres(n, h, taa_to_transform(np.array([0.0, 0.0, height, 0.0, 0.0, 0.0])))
    np.testing.assert_allclose(centres[:, :2], 0.0, rtol=0, atol=SPACING_TOL)
    np.testing.assert_allclose(np.diff(centres[:, 2]), height / n, rtol=0, atol=SPACING_TOL)


# --- rotations ------------------------------------------------------------------


def test_recursive_rotations_n4_is_slerp():
    rng = np.random.default_rng(22)
    for _ in range(50):
        goal = Rotation.from_rotvec(rng.uniform(0.0, 3.0) * random_unit(rng))
        R = recursive_rotations(4, goal.as_matrix())
        assert R.shape == (5, 3, 3)
        slerp = Slerp([0.0, 1.0], Rotation.concatenate([Rotation.identity(), goal]))
        expected = slerp(np.arange(5) / 4).as_matrix()
        assert np.abs(R - expected).max() < ROTATION_TOL


def test_recursive_rotations_n3_middle_plates_share_the_average():
    rng = np.random.default_rng(23)
    for _ in range(50):
        goal = Rotation.from_rotvec(rng.uniform(0.0, 3.0) * random_unit(rng))
        R = recursive_rotations(3, goal.as_matrix())
        half = Rotation.from_rotvec(0.5 * goal.as_rotvec()).as_matrix()
        np.testing.assert_array_equal(R[0], np.eye(3))
        assert np.abs(R[3] - goal.as_matrix()).max() < ROTATION_TOL
        np.testing.assert_array_equal(R[1], R[2])
        assert np.abs(R[1] - half).max() < ROTATION_TOL


# --- recourse: rescaling an SP's translation --------------------------------------


def random_sp_pose(sp, rng):
    rest = sp.T_bottom_top_rest
    p = rest[:3, 3] + np.array([*rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.2, 0.2)])
    return make_transform(rotvec_to_matrix(rng.uniform(-0.7, 0.7, 3)), p)


@pytest.mark.parametrize("i", [0, 1])
def test_translation_scale_interval_keeps_legs_in_bounds(config, i):
    sp = config.sp(i)
    rng = np.random.default_rng(24 + i)
    found = {"in_bounds": 0, "rescalable": 0, "none": 0}
    for _ in range(N_RANDOM):
        T = random_sp_pose(sp, rng)
        interval = translation_scale_interval(sp, T)
        if interval is None:
            found["none"] += 1
            # No scale on a fine grid works either.
            assert not any(
                in_bounds(sp, scaled(T, s), tol=-LENGTH_TOL) for s in np.linspace(0, 3, 601)
            )
            continue
        lo, hi = map(float, interval)
        assert 0.0 <= lo <= hi < math.inf
        for s in (lo, 0.5 * (lo + hi), hi):
            assert in_bounds(sp, scaled(T, s)), (s, leg_lengths(sp, scaled(T, s)))
        # Just outside a (positive) end, some leg leaves its bounds: the interval is maximal.
        for s in ([lo * (1 - BEYOND_STEP)] if lo > 0 else []) + [hi * (1 + BEYOND_STEP)]:
            assert not in_bounds(sp, scaled(T, s), tol=0.0), s
        if in_bounds(sp, T, tol=0.0):
            found["in_bounds"] += 1
            assert lo <= 1.0 <= hi  # the interval around s = 1 when s = 1 already works
        else:
            found["rescalable"] += 1
    assert all(v > 0 for v in found.values()), found  # every branch was exercised


@pytest.mark.parametrize("i", [0, 1])
def test_rescale_long_legs_into_bounds(config, i):
    sp = config.sp(i)
    T = make_transform(rotvec_to_matrix([0.1, -0.2, 0.15]), [0.05, 0.03, 0.62])
    assert np.any(leg_lengths(sp, T) > sp.length_max)
    fixed = rescale_into_bounds(sp, T)
    assert fixed is not None
    L = leg_lengths(sp, fixed)
    assert np.all(L >= sp.length_min - LENGTH_TOL) and np.all(L <= sp.length_max + LENGTH_TOL)
    assert L.max() == pytest.approx(sp.length_max, abs=LENGTH_TOL)  # the scale nearest 1
    np.testing.assert_array_equal(fixed[:3, :3], T[:3, :3])
    np.testing.assert_array_equal(fixed[3], [0.0, 0.0, 0.0, 1.0])
    p, q = T[:3, 3], fixed[:3, 3]
    assert np.linalg.norm(np.cross(p / np.linalg.norm(p), q / np.linalg.norm(q))) < PARALLEL_TOL
    assert 0 < p @ q < p @ p  # same direction, shorter


@pytest.mark.parametrize("i", [0, 1])
def test_unfixable_pose_gives_none(config, i):
    sp = config.sp(i)
    T = make_transform(rotvec_to_matrix([0.8, 0.8, 0.0]), [0.0, 0.0, 0.5])
    L = leg_lengths(sp, T)
    assert L.min() < sp.length_min and L.max() > sp.length_max
    assert translation_scale_interval(sp, T) is None
    assert rescale_into_bounds(sp, T) is None


def test_zero_translation_out_of_bounds_gives_none(config):
    sp = config.sp(0)
    T = make_transform(np.eye(3), np.zeros(3))  # plates coincide: legs 0.087 m < L_min
    assert not in_bounds(sp, T)
    with np.errstate(invalid="ignore", divide="ignore"):
        assert translation_scale_interval(sp, T) is None
        assert rescale_into_bounds(sp, T) is None
