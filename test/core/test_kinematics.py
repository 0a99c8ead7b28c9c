"""Inverse kinematics and the validity constraints (assembler_ros.core.kinematics)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assembler_ros.core.chain import compose
from assembler_ros.core.kinematics import (
    VALIDITY_TOL,
    chain_leg_lengths,
    kinematic_violations,
    leg_lengths,
    leg_vectors,
    sp_margins,
)
from assembler_ros.core.transforms import make_transform, taa_to_transform

LENGTH_TOL = 1e-6  # m, NOTES.md reference lengths have 6 decimals
MARGIN_TOL = 1e-12  # margin units (m or cosine): same formula, different arithmetic
EE_REL_TOL = 1e-9  # relative, end-effector error of a known offset (norm of a rotvec)
# Paper Section 5 table (NOTES.md), written out here rather than read from the config.
L_MIN, L_MAX = 0.38044, 0.580434  # m
COS_THETA_MAX = math.cos(math.radians(55.0))
COS_THETA_R_MAX = math.cos(math.radians(60.0))
REST_LENGTH = 0.480437  # m
REST = [0.0, 0.0, 0.5069351, 0.0, 0.0, 0.0]  # TAA of every SP at rest

# NOTES.md single-SP references: TAA -> leg lengths (m).
REFERENCE_LENGTHS = {
    (0.03, -0.02, 0.49, 0.08, -0.05, 0.10): [
        0.460649,
        0.475585,
        0.480444,
        0.463646,
        0.447145,
        0.465021,
    ],
    (-0.06, 0.04, 0.46, -0.15, 0.20, -0.10): [
        0.441268,
        0.411594,
        0.398089,
        0.459922,
        0.489755,
        0.444761,
    ],
}


def stack_with(config, i, taa, base=None):
    """The rest stack with SP i's relative pose replaced by ``taa``."""
    rel = np.repeat(taa_to_transform(REST)[None], config.num_sps, axis=0)
    rel[i] = taa_to_transform(np.asarray(taa, dtype=float))
    return compose(rel, base)


def margins_by_hand(sp, T):
    """Eqs. 8-12 leg by leg from the paper's definitions; name -> list over legs."""
    R, p = T[:3, :3], T[:3, 3]
    R0, p0 = sp.T_bottom_top_rest[:3, :3], sp.T_bottom_top_rest[:3, 3]
    out = {
        k: [] for k in ("leg_length_min", "leg_length_max", "bottom_angle", "top_angle", "leg_up")
    }
    for b, t in zip(sp.joints_bottom, sp.joints_top):
        L = R @ t + p - b
        L_rest = R0 @ t + p0 - b
        n = math.sqrt(L @ L)
        out["leg_length_min"].append(n - L_MIN)  # eq. 8
        out["leg_length_max"].append(L_MAX - n)
        out["bottom_angle"].append(
            L @ L_rest / (n * math.sqrt(L_rest @ L_rest)) - COS_THETA_MAX
        )  # eq. 9
        RL = R @ L_rest
        out["top_angle"].append(L @ RL / (n * math.sqrt(RL @ RL)) - COS_THETA_MAX)  # eq. 10
        out["leg_up"].append(L[2])  # eq. 11
    for k, axis in enumerate("xyz"):
        e = np.eye(3)[k]
        out[f"plate_rotation_{axis}"] = [e @ R @ e - COS_THETA_R_MAX]  # eq. 12
    return out


def test_leg_lengths_at_rest(config):
    lengths = chain_leg_lengths(config, config.rest_plates())
    assert lengths.shape == (config.num_sps, 6)
    np.testing.assert_allclose(lengths, REST_LENGTH, rtol=0, atol=LENGTH_TOL)


@pytest.mark.parametrize("taa", REFERENCE_LENGTHS, ids=["pose1", "pose2"])
def test_reference_leg_lengths(config, taa):
    lengths = leg_lengths(config.sp(0), taa_to_transform(np.array(taa)))
    np.testing.assert_allclose(lengths, REFERENCE_LENGTHS[taa], rtol=0, atol=LENGTH_TOL)


def test_ik_is_frame_consistent(config, random_valid_stack):
    rng = np.random.default_rng(21)
    for _ in range(20):
        plates = random_valid_stack(rng)
        lengths = chain_leg_lengths(config, plates)
        for i in range(config.num_sps):
            sp = config.sp(i)
            Tb, Tt = plates[i], plates[i + 1]
            rel = np.linalg.inv(Tb) @ Tt
            for j, (b, t) in enumerate(zip(sp.joints_bottom, sp.joints_top)):
                b_base = Tb[:3, :3] @ b + Tb[:3, 3]
                t_base = Tt[:3, :3] @ t + Tt[:3, 3]
                L = rel[:3, :3] @ t + rel[:3, 3] - b  # SP frame
                np.testing.assert_allclose(leg_vectors(sp, rel)[j], L, rtol=0, atol=MARGIN_TOL)
                np.testing.assert_allclose(
                    Tb[:3, :3] @ L, t_base - b_base, rtol=0, atol=MARGIN_TOL
                )
                assert abs(lengths[i, j] - np.linalg.norm(t_base - b_base)) < MARGIN_TOL


def test_sp_margins_match_eqs_8_to_12(config):
    """Wide random poses, valid or not, on an even and an odd SP."""
    rng = np.random.default_rng(22)
    for i in (0, 1):
        sp = config.sp(i)
        for _ in range(200):
            taa = np.r_[
                rng.uniform(-0.3, 0.3, 2),
                rng.uniform(-0.5, 0.7),
                Rotation.random(random_state=rng).as_rotvec(),
            ]
            T = taa_to_transform(taa)
            got, want = sp_margins(sp, T), margins_by_hand(sp, T)
            assert set(got) == set(want)
            for name in want:
                np.testing.assert_allclose(
                    got[name], want[name], rtol=0, atol=MARGIN_TOL, err_msg=name
                )


def test_rest_stack_is_valid(config):
    plates = config.rest_plates()
    assert kinematic_violations(config, plates) == []
    assert kinematic_violations(config, plates, plates[-1]) == []
    for sp in config.sps:
        assert all(np.all(m > 0) for m in sp_margins(sp, sp.T_bottom_top_rest).values())


# (SP index, TAA of that SP, constraint -> legs expected violated (None: a per-SP
# constraint), constraints that must not be violated)
CASES = {
    "too_long": (1, [0, 0, 0.62, 0, 0, 0], {"leg_length_max": range(6)}, ["leg_length_min"]),
    "too_short": (2, [0, 0, 0.40, 0, 0, 0], {"leg_length_min": range(6)}, ["leg_length_max"]),
    "sideways": (
        0,
        [0.4, 0, 0.25, 0, 0, 0],
        {"bottom_angle": range(6), "top_angle": range(6)},
        ["leg_length_min", "leg_length_max", "leg_up"],
    ),
    "sideways_tilted_with_legs": (
        0,
        [0.4, 0, 0.3, 0, 0.6, 0],
        {"bottom_angle": [0, 1]},
        ["top_angle"],
    ),
    "tilted_against_legs": (
        0,
        [0.2, 0, 0.45, 0, -0.6, 0],
        {"top_angle": range(6)},
        ["bottom_angle"],
    ),
    "rot_70_x": (
        2,
        [0, 0, 0.5069351, math.radians(70), 0, 0],
        {"plate_rotation_y": None, "plate_rotation_z": None},
        ["plate_rotation_x"],
    ),
    "below_bottom": (3, [0, 0, -0.45, 0, 0, 0], {"leg_up": range(6)}, []),
}


@pytest.mark.parametrize("i, taa, expected, absent", CASES.values(), ids=CASES.keys())
def test_constraint_detected_by_name(config, i, taa, expected, absent):
    plates = stack_with(config, i, taa)
    found = kinematic_violations(config, plates)
    by_hand = margins_by_hand(config.sp(i), taa_to_transform(np.array(taa, dtype=float)))
    assert {v.sp for v in found} == {i}  # the other SPs are at rest
    for v in found:  # every report is a real violation with the paper's margin
        assert v.margin < -VALIDITY_TOL
        assert abs(v.margin - by_hand[v.constraint][v.leg or 0]) < MARGIN_TOL
    names = {v.constraint for v in found}
    assert not names & set(absent)
    for name, legs in expected.items():
        got = sorted(v.leg for v in found if v.constraint == name)
        assert got == ([None] if legs is None else list(legs)), name


def test_length_margins_are_signed_distances(config):
    """Too long by d -> margin -d; too short by d -> margin -d."""
    sp = config.sp(1)
    for z, name, bound in ((0.62, "leg_length_max", L_MAX), (0.40, "leg_length_min", L_MIN)):
        T = taa_to_transform(np.array([0, 0, z, 0, 0, 0.0]))
        lengths = np.linalg.norm(leg_vectors(sp, T), axis=1)
        found = [
            v
            for v in kinematic_violations(config, stack_with(config, 1, [0, 0, z, 0, 0, 0]))
            if v.constraint == name
        ]
        np.testing.assert_allclose(
            [v.margin for v in found], -np.abs(lengths - bound), rtol=0, atol=MARGIN_TOL
        )


def test_rotation_margins_use_diagonal(config):
    """70 deg about x: R[1,1] = R[2,2] = cos 70 < cos 60, R[0,0] = 1."""
    found = kinematic_violations(config, stack_with(config, 2, CASES["rot_70_x"][1]))
    margins = {v.constraint: v.margin for v in found if v.constraint.startswith("plate_rotation")}
    expected = math.cos(math.radians(70)) - COS_THETA_R_MAX
    assert margins == pytest.approx(
        {"plate_rotation_y": expected, "plate_rotation_z": expected}, abs=MARGIN_TOL
    )


@pytest.mark.parametrize("delta, flagged", [(0.5 * VALIDITY_TOL, False), (2 * VALIDITY_TOL, True)])
def test_validity_tolerance(config, delta, flagged):
    """A leg longer than L_max by less than the tolerance is accepted."""
    sp = config.sp(0)
    rest = sp.rest_legs
    j = np.argmax(np.linalg.norm(rest, axis=1))  # legs differ by ~1e-7 (6-decimal tables)
    horizontal = np.linalg.norm(rest[j, :2])
    dz = math.sqrt((L_MAX + delta) ** 2 - horizontal**2) - rest[j, 2]  # raise the top plate by dz
    plates = stack_with(config, 0, np.r_[0, 0, REST[2] + dz, 0, 0, 0])
    assert abs(chain_leg_lengths(config, plates)[0].max() - (L_MAX + delta)) < MARGIN_TOL
    names = [v.constraint for v in kinematic_violations(config, plates)]
    assert names == (["leg_length_max"] * 6 if flagged else [])


def test_base_must_be_identity(config):
    rel = np.repeat(taa_to_transform(REST)[None], config.num_sps, axis=0)
    moved = compose(rel, make_transform(np.eye(3), [0.01, -0.02, 0.0]))
    found = kinematic_violations(config, moved)
    assert [(v.constraint, v.sp, v.leg) for v in found] == [("base_position", None, None)]
    assert found[0].margin == pytest.approx(-math.hypot(0.01, 0.02), abs=MARGIN_TOL)
    turned = compose(rel, taa_to_transform([0, 0, 0, 0.0, 0.02, 0.0]))
    found = kinematic_violations(config, turned)
    assert [v.constraint for v in found] == ["base_rotation"]
    assert found[0].margin == pytest.approx(-0.02, abs=MARGIN_TOL)


def test_end_effector_goal(config, random_valid_stack):
    rng = np.random.default_rng(23)
    plates = random_valid_stack(rng)
    ee = plates[-1]
    assert kinematic_violations(config, plates, ee) == []
    for scale, flagged in ((0.5 * VALIDITY_TOL, False), (1e-3, True), (0.1, True)):
        dp = rng.normal(size=3)
        dp *= scale / np.linalg.norm(dp)
        dr = Rotation.random(random_state=rng).as_rotvec()
        dr *= scale / np.linalg.norm(dr)
        goal = make_transform(ee[:3, :3] @ Rotation.from_rotvec(dr).as_matrix(), ee[:3, 3] + dp)
        found = kinematic_violations(config, plates, goal)
        if not flagged:
            assert found == []
            continue
        assert [v.constraint for v in found] == ["end_effector_position", "end_effector_rotation"]
        assert found[0].margin == pytest.approx(-scale, rel=EE_REL_TOL)
        assert found[1].margin == pytest.approx(-scale, rel=EE_REL_TOL)


def test_wrong_number_of_plates(config):
    plates = config.rest_plates()
    for bad in (plates[:-1], np.concatenate([plates, plates[-1:]])):
        with pytest.raises(ValueError):
            kinematic_violations(config, bad)
