"""Force-free least-squares FK, N1 (assembler_ros.core.fk_n1), re-checked with numpy IK."""

import numpy as np
import pytest

from assembler_ros.core.chain import decompose
from assembler_ros.core.fk_n1 import N1_TOL, least_squares_fk
from assembler_ros.core.kinematics import VALIDITY_TOL, leg_lengths, sp_margins
from assembler_ros.core.transforms import make_transform, rotvec_to_matrix

N_POSES = 4  # random valid poses per SP geometry
WARM_TRANSLATION = 0.005  # m: warm start this far (per component, at most) from the answer
WARM_ROTATION = 0.02  # rad: and rotated by up to this
OUT_OF_RANGE = 0.05  # m beyond a leg bound: no valid pose has such lengths
OBJECTIVE_TOL = 1e-9  # m^2: N1's squared residual vs a known valid pose's
# m: the rest legs differ by ~1e-7 (joint tables rounded), so a lift has them this close
LIFT_SPREAD = 1e-6
NEAR_BOUND_TOL = 1e-5  # m: N1's legs end this close to L_max (no worse than the lift)


def min_margin(sp, T):
    return min(float(np.min(m)) for m in sp_margins(sp, T).values())


def nearby(rng, T):
    """T moved by a small random rigid motion: a warm start near it."""
    axis = rng.normal(size=3)
    R = rotvec_to_matrix(axis / np.linalg.norm(axis) * rng.uniform(0, WARM_ROTATION))
    return make_transform(
        R @ T[:3, :3], T[:3, 3] + rng.uniform(-WARM_TRANSLATION, WARM_TRANSLATION, 3)
    )


def vertical_lift(sp, length):
    """The rest pose lifted straight up until its longest leg has ``length`` (bisection on
    height)."""
    lo, hi = 0.0, 1.0
    rest = sp.T_bottom_top_rest
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        T = rest.copy()
        T[2, 3] += mid
        lo, hi = (mid, hi) if leg_lengths(sp, T).max() < length else (lo, mid)
    T = rest.copy()
    T[2, 3] += lo
    return T


@pytest.mark.parametrize("i", [0, 1])  # even and odd (rotated) joint tables
def test_reachable_lengths_reproduced(config, random_valid_stack, i):
    rng = np.random.default_rng(40 + i)
    sp = config.sp(i)
    for _ in range(N_POSES):
        T_true = decompose(random_valid_stack(rng))[i]
        target = leg_lengths(sp, T_true)
        result = least_squares_fk(sp, target, nearby(rng, T_true))
        assert result.ok
        got = leg_lengths(sp, result.T_bottom_top)
        assert np.max(np.abs(got - target)) <= N1_TOL
        assert result.residual == pytest.approx(float(np.max(np.abs(got - target))), abs=1e-15)
        assert min_margin(sp, result.T_bottom_top) >= -VALIDITY_TOL
        R = result.T_bottom_top[:3, :3]  # a proper rigid transform
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_array_equal(result.T_bottom_top[3], [0, 0, 0, 1])


@pytest.mark.parametrize("i", [0, 1])
def test_unreachable_long_legs_give_the_nearest_valid_pose(config, i):
    sp = config.sp(i)
    target = np.full(6, sp.length_max + OUT_OF_RANGE)
    result = least_squares_fk(sp, target, sp.T_bottom_top_rest)
    T = result.T_bottom_top
    assert min_margin(sp, T) >= -VALIDITY_TOL  # valid, even though the lengths cannot be met
    got = leg_lengths(sp, T)
    assert np.all(got <= sp.length_max + VALIDITY_TOL)
    assert result.residual > 0
    assert result.residual >= OUT_OF_RANGE - VALIDITY_TOL  # no valid leg gets closer than L_max
    # The rest pose lifted until its legs reach L_max is valid and (nearly) the best possible.
    best = vertical_lift(sp, sp.length_max)
    lift = leg_lengths(sp, best)
    assert np.all(lift <= sp.length_max) and np.all(lift >= sp.length_max - LIFT_SPREAD)
    assert min_margin(sp, best) >= 0
    assert np.sum((got - target) ** 2) <= np.sum((lift - target) ** 2) + OBJECTIVE_TOL
    assert np.all(got >= sp.length_max - NEAR_BOUND_TOL)
    assert result.ok


@pytest.mark.parametrize("i", [0, 1])
def test_unreachable_short_legs_give_a_valid_pose(config, i):
    sp = config.sp(i)
    target = np.full(6, sp.length_min - OUT_OF_RANGE)
    result = least_squares_fk(sp, target, sp.T_bottom_top_rest)
    got = leg_lengths(sp, result.T_bottom_top)
    assert min_margin(sp, result.T_bottom_top) >= -VALIDITY_TOL
    assert np.all(got >= sp.length_min - VALIDITY_TOL)
    assert result.residual >= OUT_OF_RANGE - VALIDITY_TOL
    assert result.residual == pytest.approx(float(np.max(np.abs(got - target))), abs=1e-15)
