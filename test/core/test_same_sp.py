"""Same-SP initialiser (assembler_ros.core.same_sp, NOTES.md "Initialisers")."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.kinematics import end_effector_error, kinematic_violations
from assembler_ros.core.same_sp import normalise_rotation, same_sp_init
from assembler_ros.core.transforms import (
    make_transform,
    matrix_to_rotvec,
    rotvec_to_matrix,
    taa_to_transform,
    transform_to_taa,
)

PLATE_TOL = 1e-9  # m and rotation-matrix entries: a reproduced plate pose
EE_TOL = 1e-9  # m and rad: end effector vs goal after the linear solve
SHARED_REL_TOL = 1e-12  # relative to max(1, |p|): SP relative poses of one stack agree
ROTVEC_TOL = 1e-12  # rad: normalise_rotation / expected shared rotation vectors
MAX_SHARED_ROTATION = 0.5  # rad, angle of the random shared SP rotation
MAX_SHARED_TILT = math.radians(60.0)  # shared translation within this of vertical
SHARED_LENGTH = (0.45, 0.56)  # m, |p| of the random shared SP translation
N_STACK_GOALS = 50  # valid same-SP stacks checked
N_RANDOM_GOALS = 300  # arbitrary goals checked for the end-effector identity


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def tilt(p):
    """rad, angle between p and +z."""
    return math.acos(float(np.clip(p[2] / np.linalg.norm(p), -1.0, 1.0)))


def same_sp_stack(config, T_shared):
    return compose(np.repeat(T_shared[None], config.num_sps, axis=0))


def random_valid_shared_stacks(config, rng, count):
    out = []
    for _ in range(100 * count):
        R = rotvec_to_matrix(rng.uniform(0, MAX_SHARED_ROTATION) * random_unit(rng))
        t, phi = rng.uniform(0, MAX_SHARED_TILT), rng.uniform(0, 2 * math.pi)
        p = rng.uniform(*SHARED_LENGTH) * np.array(
            [math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)]
        )
        plates = same_sp_stack(config, make_transform(R, p))
        if kinematic_violations(config, plates) == []:
            out.append(plates)
            if len(out) == count:
                return out
    raise RuntimeError(f"only {len(out)} valid same-SP stacks drawn")


def assert_shared(rel):
    """Every SP relative pose of a stack is the same one."""
    scale = max(1.0, float(np.abs(rel[0][:3, 3]).max()))
    for T in rel[1:]:
        assert np.abs(T - rel[0]).max() < SHARED_REL_TOL * scale


def first_try_translation(n, goal):
    """Shared translation of the un-reflected try, computed with scipy (independently)."""
    R = Rotation.from_rotvec(goal[3:] / n).as_matrix()
    S = sum(np.linalg.matrix_power(R, k) for k in range(n))
    return np.linalg.solve(S, goal[:3])


def test_reproduces_same_sp_stacks(config):
    rng = np.random.default_rng(11)
    stacks = random_valid_shared_stacks(config, rng, N_STACK_GOALS)
    for plates in stacks:
        goal = transform_to_taa(plates[-1])
        result = same_sp_init(config, goal)
        assert result.accepted and not result.reflected
        assert result.T_base_plate.shape == plates.shape
        assert np.abs(result.T_base_plate - plates).max() < PLATE_TOL
        assert kinematic_violations(config, result.T_base_plate, plates[-1]) == []


def test_end_effector_hits_any_goal(config):
    """The linear solve hits the goal exactly whatever the goal, valid or not,
    including rotation vectors longer than 2 pi."""
    rng = np.random.default_rng(12)
    for _ in range(N_RANDOM_GOALS):
        goal = np.concatenate(
            [
                rng.uniform(-1.5, 1.5, 2),
                [rng.uniform(-1.0, 3.0)],
                rng.uniform(0, 9.0) * random_unit(rng),
            ]
        )
        result = same_sp_init(config, goal)
        plates = result.T_base_plate
        assert plates.shape == (config.num_sps + 1, 4, 4)
        np.testing.assert_array_equal(plates[0], np.eye(4))
        dp, dr = end_effector_error(plates[-1], taa_to_transform(goal))
        assert dp < EE_TOL and dr < EE_TOL, (goal, dp, dr)
        assert_shared(decompose(plates))


def test_normalise_rotation():
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    for k in (1, 2, 3):
        r = normalise_rotation((2 * math.pi * k + 0.3) * axis)
        np.testing.assert_allclose(r, 0.3 * axis, rtol=0, atol=ROTVEC_TOL)
    for angle in (0.0, 1e-9, 1.0, math.pi, 3.5, 2 * math.pi - 1e-6):
        r = angle * axis
        np.testing.assert_array_equal(normalise_rotation(r), r)


def test_reflected_try_is_used_when_first_tilts_too_far(config):
    n = config.num_sps
    # A shared pose rotated 1 rad about x: the stack turns 4 rad > pi, so the goal's TAA
    # (angle in [0, pi]) is the other way round, and only the reflected try recovers it.
    T_shared = make_transform(rotvec_to_matrix([1.0, 0.0, 0.0]), [0.0, 0.0, 0.5])
    plates = same_sp_stack(config, T_shared)
    goal = transform_to_taa(plates[-1])
    r = goal[3:]
    assert np.linalg.norm(r) < math.pi
    assert tilt(first_try_translation(n, goal)) > math.radians(60.0)

    result = same_sp_init(config, goal)
    assert result.reflected
    assert result.accepted
    theta = np.linalg.norm(r)
    expected = r * (theta - 2 * math.pi) / theta / n  # NOTES.md: r' = r (|r| - 2 pi)/|r|
    rel = decompose(result.T_base_plate)
    assert_shared(rel)
    np.testing.assert_allclose(matrix_to_rotvec(rel[0][:3, :3]), expected, rtol=0, atol=ROTVEC_TOL)
    assert np.abs(result.T_base_plate - plates).max() < PLATE_TOL
    assert tilt(rel[0][:3, 3]) < math.radians(60.0)
    dp, dr = end_effector_error(result.T_base_plate[-1], taa_to_transform(goal))
    assert dp < EE_TOL and dr < EE_TOL


def test_neither_try_accepted_returns_the_more_vertical(config):
    n = config.num_sps
    T_shared = make_transform(rotvec_to_matrix([0.0, 0.0, 0.7]), [0.4, 0.0, 0.15])  # ~70 deg tilt
    goal = transform_to_taa(same_sp_stack(config, T_shared)[-1])
    r = goal[3:]
    theta = np.linalg.norm(r)
    first = first_try_translation(n, goal)
    second = first_try_translation(
        n, np.concatenate([goal[:3], r * (theta - 2 * math.pi) / theta])
    )
    assert tilt(first) > math.radians(60.0) and tilt(second) > math.radians(60.0)

    result = same_sp_init(config, goal)
    assert not result.accepted
    assert result.reflected == (tilt(second) < tilt(first))
    p = decompose(result.T_base_plate)[0][:3, 3]
    assert tilt(p) == pytest.approx(min(tilt(first), tilt(second)), abs=1e-9)
    dp, dr = end_effector_error(result.T_base_plate[-1], taa_to_transform(goal))
    assert dp < EE_TOL and dr < EE_TOL


def test_rest_goal_gives_rest_stack(config):
    h = float(config.rest_pose[2])
    result = same_sp_init(config, np.array([0.0, 0.0, config.num_sps * h, 0.0, 0.0, 0.0]))
    assert result.accepted
    assert not result.reflected
    assert np.abs(result.T_base_plate - config.rest_plates()).max() < PLATE_TOL
