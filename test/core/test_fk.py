"""Forward kinematics (assembler_ros.core.fk): round trips, Jacobian, failures, the batched chain
FK."""

import dataclasses

import numpy as np
import pytest

from assembler_ros.core import fk
from assembler_ros.core.fk import (
    FK_TOL,
    FKStatus,
    chain_forward_kinematics,
    forward_kinematics,
    length_jacobian,
)
from assembler_ros.core.kinematics import VALIDITY_TOL, leg_lengths, sp_margins
from assembler_ros.core.transforms import make_transform, matrix_to_rotvec, rotvec_to_matrix

ROUND_TRIP_POS_TOL = 1e-9  # m, |p_fk - p_true|; FK converges to FK_TOL = 1e-12 m in lengths
ROUND_TRIP_ROT_TOL = 1e-9  # rad, angle of R_true^T R_fk
N_ROUND_TRIP = 100  # valid random poses per SP (the brief asks for >= 100)
POSE_TRANSLATION = 0.04  # m, +- per component around rest (z included)
POSE_ROTATION = 0.25  # rad, +- per rotation-vector component
WARM_START_TRANSLATION = 0.01  # m, distance of the perturbed warm start from the true pose
WARM_START_ROTATION = 0.05  # rad, angle of the perturbed warm start from the true pose
JACOBIAN_FD_STEP = 1e-6  # m and rad, central-difference step
JACOBIAN_REL_TOL = 1e-7  # relative to max |J|: O(step^2) truncation + O(eps/step) rounding
N_JACOBIAN = 10  # random poses per SP for the Jacobian check
FAR_START_ANGLE = 3.0  # rad, warm starts rotated this far from the rest orientation
N_FAR_STARTS = 40  # heavily rotated starts tried (fixed seed)
ORTHONORMAL_TOL = 1e-9  # |R^T R - I|, det R - 1 of any returned pose
SP_IDS = ["even_sp0", "odd_sp1"]
N_CHAINS = 30  # random chains solved batched and SP by SP


def is_valid(sp, T):
    return all(np.all(m >= -VALIDITY_TOL) for m in sp_margins(sp, T).values())


def random_valid_poses(sp, rng, count):
    """Random TAA around rest (uniform box), keeping only poses with no violation."""
    rest = sp.T_bottom_top_rest
    poses = []
    for _ in range(50 * count):
        p = rest[:3, 3] + rng.uniform(-POSE_TRANSLATION, POSE_TRANSLATION, 3)
        R = rotvec_to_matrix(rng.uniform(-POSE_ROTATION, POSE_ROTATION, 3)) @ rest[:3, :3]
        T = make_transform(R, p)
        if is_valid(sp, T):
            poses.append(T)
            if len(poses) == count:
                return poses
    raise RuntimeError(f"only {len(poses)} valid poses drawn")


def unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def perturb(T, rng, dp, angle):
    """T moved by exactly dp m (random direction) and rotated by exactly ``angle`` rad."""
    return make_transform(
        rotvec_to_matrix(angle * unit(rng)) @ T[:3, :3], T[:3, 3] + dp * unit(rng)
    )


def pose_error(T_a, T_b):
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(np.linalg.norm(matrix_to_rotvec(T_a[:3, :3].T @ T_b[:3, :3])))
    return dp, dr


def assert_rigid(T):
    R = T[:3, :3]
    assert np.abs(R.T @ R - np.eye(3)).max() < ORTHONORMAL_TOL
    assert abs(np.linalg.det(R) - 1.0) < ORTHONORMAL_TOL
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def max_length_error(sp, T, lengths):
    return float(np.max(np.abs(leg_lengths(sp, T) - lengths)))


# --- round trip ----------------------------------------------------------------


@pytest.mark.parametrize("i", [0, 1], ids=SP_IDS)
@pytest.mark.parametrize("start", ["rest", "perturbed"])
def test_fk_inverts_ik(config, i, start):
    sp = config.sp(i)
    rng = np.random.default_rng(100 + i)
    poses = random_valid_poses(sp, rng, N_ROUND_TRIP)
    assert len(poses) >= 100
    for T in poses:
        lengths = leg_lengths(sp, T)
        T_start = (
            None
            if start == "rest"
            else perturb(T, rng, WARM_START_TRANSLATION, WARM_START_ROTATION)
        )
        result = forward_kinematics(sp, lengths, T_start)
        assert result.status is FKStatus.CONVERGED
        assert result.ok
        assert result.residual < FK_TOL
        assert max_length_error(sp, result.T_bottom_top, lengths) == result.residual
        dp, dr = pose_error(result.T_bottom_top, T)
        assert dp < ROUND_TRIP_POS_TOL, (dp, T)
        assert dr < ROUND_TRIP_ROT_TOL, (dr, T)
        assert_rigid(result.T_bottom_top)


def test_rest_lengths_give_rest_pose(config):
    for i in (0, 1):
        sp = config.sp(i)
        rest = sp.T_bottom_top_rest
        result = forward_kinematics(
            sp, leg_lengths(sp, rest), perturb(rest, np.random.default_rng(i), 0.01, 0.05)
        )
        assert result.status is FKStatus.CONVERGED
        dp, dr = pose_error(result.T_bottom_top, rest)
        assert dp < ROUND_TRIP_POS_TOL and dr < ROUND_TRIP_ROT_TOL


# --- Jacobian -------------------------------------------------------------------


@pytest.mark.parametrize("i", [0, 1], ids=SP_IDS)
def test_length_jacobian_matches_finite_differences(config, i):
    sp = config.sp(i)
    rng = np.random.default_rng(200 + i)
    poses = random_valid_poses(sp, rng, N_JACOBIAN) + [sp.T_bottom_top_rest]
    h = JACOBIAN_FD_STEP
    for T in poses:
        J = length_jacobian(sp, T)
        assert J.shape == (6, 6)
        fd = np.empty((6, 6))
        for k in range(6):
            d = np.zeros(6)
            d[k] = h

            def moved(x, T=T):  # T -> [exp([omega]) R, p + v], x = (v, omega)
                return make_transform(rotvec_to_matrix(x[3:]) @ T[:3, :3], T[:3, 3] + x[:3])

            fd[:, k] = (leg_lengths(sp, moved(d)) - leg_lengths(sp, moved(-d))) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(J - fd).max() < JACOBIAN_REL_TOL * scale, np.abs(J - fd).max() / scale


# --- far starts and the least-squares fallback ------------------------------------


def check_honest_result(sp, result, lengths, T_start):
    """Whatever the status, the result says what it did: no silent reset to home."""
    assert result.status in (FKStatus.CONVERGED, FKStatus.CONVERGED_FALLBACK, FKStatus.FAILED)
    assert_rigid(result.T_bottom_top)
    # The reported residual is the true residual of the returned pose.
    assert max_length_error(sp, result.T_bottom_top, lengths) == pytest.approx(
        result.residual, rel=1e-9, abs=1e-15
    )
    if result.ok:
        assert result.residual < FK_TOL
    else:
        assert result.residual > FK_TOL
        start_was_rest = np.array_equal(T_start, sp.T_bottom_top_rest)
        if not start_was_rest:
            assert not np.allclose(result.T_bottom_top, sp.T_bottom_top_rest, atol=1e-9)


@pytest.mark.parametrize("i", [0, 1], ids=SP_IDS)
def test_far_starts_converge_or_fail_honestly(config, i):
    sp = config.sp(i)
    rng = np.random.default_rng(300 + i)
    targets = random_valid_poses(sp, rng, N_FAR_STARTS)
    rest = sp.T_bottom_top_rest
    statuses = []
    for T_true in targets:
        lengths = leg_lengths(sp, T_true)
        T_start = make_transform(rotvec_to_matrix(FAR_START_ANGLE * unit(rng)), rest[:3, 3])
        result = forward_kinematics(sp, lengths, T_start)
        check_honest_result(sp, result, lengths, T_start)
        statuses.append(result.status)
        if result.status is FKStatus.CONVERGED_FALLBACK:
            # Newton alone from this start does not reach FK_TOL; least squares then does.
            _, _, newton_residual = fk._newton([sp], lengths[None], T_start[None])
            assert newton_residual[0] >= FK_TOL
    # With this seed the far starts exercise the fallback at least once.
    assert FKStatus.CONVERGED_FALLBACK in statuses, statuses


def test_impossible_lengths_fail_without_reset(config):
    sp = config.sp(0)
    lengths = np.full(6, 0.58)
    lengths[0] = 0.05
    # No pose realises these: |t1 - b1| <= |t1 - t0| + |t0 - b0| + |b0 - b1| (triangle
    # inequality on rigid plates), and that bound is far below leg 1's 0.58 m.
    reach = (
        np.linalg.norm(sp.joints_top[1] - sp.joints_top[0])
        + lengths[0]
        + np.linalg.norm(sp.joints_bottom[1] - sp.joints_bottom[0])
    )
    assert reach < lengths[1] - 0.1
    for T_start in (None, perturb(sp.T_bottom_top_rest, np.random.default_rng(5), 0.01, 0.05)):
        result = forward_kinematics(sp, lengths, T_start)
        assert result.status is FKStatus.FAILED
        assert not result.ok
        assert result.residual > FK_TOL
        assert max_length_error(sp, result.T_bottom_top, lengths) == pytest.approx(
            result.residual, rel=1e-9
        )
        assert not np.allclose(result.T_bottom_top, sp.T_bottom_top_rest, atol=1e-6)
        assert_rigid(result.T_bottom_top)


@pytest.mark.parametrize(
    "lengths",
    [
        [np.nan, 0.48, 0.48, 0.48, 0.48, 0.48],
        [0.48, 0.48, 0.48, 0.48, 0.48],
        [0.48, 0.48, -0.48, 0.48, 0.48, 0.48],
        [0.48, 0.48, 0.48, np.inf, 0.48, 0.48],
        [0.48, 0.48, 0.48, 0.48, 0.0, 0.48],
    ],
    ids=["nan", "five", "negative", "inf", "zero"],
)
def test_bad_lengths_raise(config, lengths):
    with pytest.raises(ValueError):
        forward_kinematics(config.sp(0), np.array(lengths))


# --- the batched chain FK -----------------------------------------------------------


def impossible_lengths():
    """Leg lengths no pose realises (see test_impossible_lengths_fail_without_reset)."""
    lengths = np.full(6, 0.58)
    lengths[0] = 0.05
    return lengths


def assert_batched_equals_alone(sps, lengths, starts):
    """The batched FK of the SPs, each result bit for bit the SP's FK alone."""
    batched = chain_forward_kinematics(sps, lengths, starts)
    assert len(batched) == len(sps)
    for sp, lj, start, b in zip(sps, lengths, starts, batched):
        alone = forward_kinematics(sp, lj, start)
        assert (b.status, b.iterations, b.residual) == (
            alone.status,
            alone.iterations,
            alone.residual,
        )
        np.testing.assert_array_equal(b.T_bottom_top, alone.T_bottom_top)
    return batched


def test_chain_fk_equals_fk_sp_by_sp(config):
    """Batching changes nothing: each SP gets the status, steps, residual and pose it gets
    alone, also with SPs in the batch that need the fallback or fail."""
    rng = np.random.default_rng(400)
    statuses = set()
    for c in range(N_CHAINS):
        sps = config.sps
        targets = [random_valid_poses(sp, rng, 1)[0] for sp in sps]
        lengths = np.array([leg_lengths(sp, T) for sp, T in zip(sps, targets)])
        starts = np.array(
            [perturb(T, rng, WARM_START_TRANSLATION, WARM_START_ROTATION) for T in targets]
        )
        if c % 3 == 1:  # a far start: Newton alone does not always make it
            starts[1] = make_transform(
                rotvec_to_matrix(FAR_START_ANGLE * unit(rng)), sps[1].T_bottom_top_rest[:3, 3]
            )
        if c % 3 == 2:
            lengths[2] = impossible_lengths()
        batched = assert_batched_equals_alone(sps, lengths, starts)
        for sp, lj, start, b in zip(sps, lengths, starts, batched):
            check_honest_result(sp, b, lj, start)
            statuses.add(b.status)
    assert statuses == set(FKStatus), statuses


def test_chain_fk_starts_from_rest(config):
    rest = np.array([sp.T_bottom_top_rest for sp in config.sps])
    lengths = np.array([leg_lengths(sp, T) for sp, T in zip(config.sps, rest)])
    for result, T in zip(chain_forward_kinematics(config.sps, lengths), rest):
        assert result.status is FKStatus.CONVERGED and result.iterations == 0
        np.testing.assert_array_equal(result.T_bottom_top, T)


@pytest.mark.parametrize("shape", [(6,), (3, 6), (4, 5)])
def test_chain_fk_rejects_wrong_shapes(config, shape):
    with pytest.raises(ValueError, match="6 finite positive leg lengths per SP"):
        chain_forward_kinematics(config.sps, np.full(shape, 0.48))


def test_chain_fk_rejects_wrong_warm_starts(config):
    lengths = np.full((config.num_sps, 6), 0.48)
    for starts in (np.eye(4), np.tile(np.eye(4), (3, 1, 1)), np.zeros((4, 3, 3))):
        with pytest.raises(ValueError, match="one \\(4, 4\\) warm start per SP"):
            chain_forward_kinematics(config.sps, lengths, starts)
    with pytest.raises(ValueError, match="one \\(4, 4\\) warm start per SP"):
        forward_kinematics(config.sp(0), lengths[0], np.eye(3))


def test_chain_fk_with_a_singular_sp_in_the_batch_equals_sp_by_sp(config):
    """An SP whose top joints coincide has a singular length Jacobian (six concurrent
    legs): Newton stops there at once, alone or batched, and the others are unaffected."""
    degenerate = dataclasses.replace(config.sp(1), joints_top=np.zeros((6, 3)))
    sps = [config.sp(0), degenerate, config.sp(2)]
    rng = np.random.default_rng(9)
    targets = [random_valid_poses(sp, rng, 1)[0] for sp in (sps[0], sps[2])]
    lengths = np.array(
        [leg_lengths(sps[0], targets[0]), np.full(6, 0.45), leg_lengths(sps[2], targets[1])]
    )
    starts = np.array(
        [
            perturb(targets[0], rng, 0.01, 0.05),
            sps[1].T_bottom_top_rest,
            perturb(targets[1], rng, 0.01, 0.05),
        ]
    )
    batched = assert_batched_equals_alone(sps, lengths, starts)
    assert batched[0].status is FKStatus.CONVERGED and batched[2].status is FKStatus.CONVERGED
    _, steps, _ = fk._newton(sps, lengths, starts)
    assert steps[1] == 0  # stopped at its singular start
    assert np.linalg.matrix_rank(length_jacobian(degenerate, starts[1])) < 6


def test_chain_fk_rejects_a_bad_length_anywhere(config):
    lengths = np.full((config.num_sps, 6), 0.48)
    lengths[3, 4] = np.nan
    with pytest.raises(ValueError, match="finite positive"):
        chain_forward_kinematics(config.sps, lengths)
