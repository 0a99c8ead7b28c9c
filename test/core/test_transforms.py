"""Rotations and homogeneous transforms (assembler_ros.core.transforms)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assembler_ros.core.transforms import (
    apply,
    inverse,
    matrix_to_rotvec,
    rotvec_to_matrix,
    skew,
    taa_to_transform,
    transform_to_taa,
    vee,
)

MATRIX_TOL = 1e-12  # matrix entries: a few hundred ulps of 1.0
ROTVEC_TOL = 1e-12  # rad, log(exp(r)) == r
SMALL_REL_TOL = 1e-9  # relative, log(exp(r)) == r for |r| in 1e-12..1e-6
POINT_TOL = 1e-12  # m, transforms of points of size ~1 m
N = 500  # random samples per property


def unit_vectors(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def rotvecs(rng, n, lo, hi):
    return unit_vectors(rng, n) * rng.uniform(lo, hi, size=(n, 1))


def random_transforms(rng, n):
    taa = np.hstack([rng.uniform(-2, 2, size=(n, 3)), rotvecs(rng, n, 0, np.pi - 1e-3)])
    return [taa_to_transform(t) for t in taa]


def test_rotvec_to_matrix_is_a_rotation():
    rng = np.random.default_rng(1)
    for r in np.vstack([rotvecs(rng, N, 0, 3 * np.pi), rotvecs(rng, 20, 0, 1e-7)]):
        R = rotvec_to_matrix(r)
        np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=MATRIX_TOL)
        assert abs(np.linalg.det(R) - 1.0) < MATRIX_TOL


def test_rotvec_to_matrix_matches_scipy():
    rng = np.random.default_rng(2)
    for r in np.vstack([rotvecs(rng, N, 0, 2 * np.pi), rotvecs(rng, 50, 0, 1e-7)]):
        np.testing.assert_allclose(
            rotvec_to_matrix(r), Rotation.from_rotvec(r).as_matrix(), rtol=0, atol=MATRIX_TOL
        )


def test_rotvec_to_matrix_and_skew_broadcast_over_leading_axes():
    """A (..., 3) batch gives exactly the (3,) results, small angles (series) included."""
    rng = np.random.default_rng(7)
    r = np.vstack(
        [rotvecs(rng, 20, 0, 2 * np.pi), rotvecs(rng, 4, 0, 1e-9), np.zeros((1, 3))]
    ).reshape(5, 5, 3)
    R, S = rotvec_to_matrix(r), skew(r)
    assert R.shape == S.shape == (5, 5, 3, 3)
    for idx in np.ndindex(5, 5):
        np.testing.assert_array_equal(R[idx], rotvec_to_matrix(r[idx]))
        np.testing.assert_array_equal(S[idx], skew(r[idx]))
    np.testing.assert_array_equal(rotvec_to_matrix(np.zeros(3)), np.eye(3))


@pytest.mark.parametrize(
    "lo, hi",
    [(0.0, np.pi - 1e-4), (np.pi - 1e-4, np.pi - 1e-9), (np.pi / 2 - 1e-6, np.pi / 2 + 1e-6)],
    ids=["random", "near_pi", "near_half_pi"],
)
def test_log_inverts_exp(lo, hi):
    rng = np.random.default_rng(3)
    for r in rotvecs(rng, N, lo, hi):
        np.testing.assert_allclose(
            matrix_to_rotvec(rotvec_to_matrix(r)), r, rtol=0, atol=ROTVEC_TOL
        )


def test_log_inverts_exp_near_zero():
    rng = np.random.default_rng(4)
    angles = 10.0 ** rng.uniform(-12, -6, size=N)
    for r in unit_vectors(rng, N) * angles[:, None]:
        r2 = matrix_to_rotvec(rotvec_to_matrix(r))
        np.testing.assert_allclose(r2, r, rtol=0, atol=SMALL_REL_TOL * np.linalg.norm(r))


def test_log_of_identity_is_zero():
    np.testing.assert_array_equal(matrix_to_rotvec(np.eye(3)), np.zeros(3))


def test_log_at_exactly_pi_gives_the_same_matrix():
    rng = np.random.default_rng(5)
    axes = np.vstack([np.eye(3), unit_vectors(rng, N)])
    for axis in axes:
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        r = matrix_to_rotvec(R)
        assert abs(np.linalg.norm(r) - np.pi) < ROTVEC_TOL
        np.testing.assert_allclose(rotvec_to_matrix(r), R, rtol=0, atol=MATRIX_TOL)


def test_skew_and_vee_are_inverse():
    rng = np.random.default_rng(6)
    for v, u in zip(rng.normal(size=(N, 3)), rng.normal(size=(N, 3))):
        S = skew(v)
        np.testing.assert_array_equal(S, -S.T)
        np.testing.assert_allclose(S @ u, np.cross(v, u), rtol=0, atol=POINT_TOL)
        np.testing.assert_array_equal(vee(S), v)


def test_taa_round_trip():
    rng = np.random.default_rng(7)
    taa = np.hstack([rng.uniform(-2, 2, size=(N, 3)), rotvecs(rng, N, 0, np.pi - 1e-6)])
    for t in taa:
        T = taa_to_transform(t)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
        np.testing.assert_allclose(transform_to_taa(T), t, rtol=0, atol=ROTVEC_TOL)
    for T in random_transforms(rng, N):
        np.testing.assert_allclose(
            taa_to_transform(transform_to_taa(T)), T, rtol=0, atol=MATRIX_TOL
        )


def test_inverse():
    rng = np.random.default_rng(8)
    for T in random_transforms(rng, N):
        np.testing.assert_allclose(inverse(T) @ T, np.eye(4), rtol=0, atol=MATRIX_TOL)
        np.testing.assert_allclose(T @ inverse(T), np.eye(4), rtol=0, atol=MATRIX_TOL)


def test_apply_matches_homogeneous_product():
    rng = np.random.default_rng(9)
    for T in random_transforms(rng, 50):
        points = rng.uniform(-1, 1, size=(7, 3))
        expected = (T @ np.hstack([points, np.ones((7, 1))]).T).T[:, :3]
        np.testing.assert_allclose(apply(T, points), expected, rtol=0, atol=POINT_TOL)
        np.testing.assert_allclose(apply(T, points[0]), expected[0], rtol=0, atol=POINT_TOL)


@pytest.mark.parametrize("shape", [(5,), (7,), (2, 3), (6, 1), ()])
def test_taa_to_transform_rejects_wrong_shape(shape):
    with pytest.raises(ValueError):
        taa_to_transform(np.zeros(shape))
