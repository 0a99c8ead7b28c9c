"""CasADi expressions (assembler_ros.core.symbolic) against the numpy core.

Pinocchio-style parity: each symbolic expression is wrapped in a ca.Function of the plate
poses (rotation matrix and position as free parameters) and evaluated at the numpy
values of random valid stacks and of strongly tilted same-SP stacks; the numpy core
(kinematics, statics, transforms) is the reference.
"""

import math

import numpy as np
import pytest

from assembler_ros.core import datasets, symbolic
from assembler_ros.core._casadi import ca
from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.kinematics import leg_vectors, sp_margins
from assembler_ros.core.same_sp import same_sp_tries
from assembler_ros.core.statics import leg_forces, leg_jacobian, leg_joints, sp_wrenches
from assembler_ros.core.transforms import cayley, make_transform, rotvec_to_matrix

N_STACKS = 20  # random valid stacks per parity property
N_TILTED_GOALS = 4  # Extreme stacks whose goals give the tilted same-SP stacks
POSITION_TOL = 1e-12  # m: joint positions and leg vectors (O(1) m numbers, a few flops)
MARGIN_TOL = 1e-12  # m / cosine: constraint margins
JACOBIAN_TOL = 1e-12  # entries of Jt (unit vectors and m-sized moments)
WRENCH_REL_TOL = 1e-12  # relative to the largest |W| entry (~700 N, ~100s N m)
FORCE_TOL = 1e-9  # N: leg forces from the symbolic W, Jt vs statics.leg_forces
ROTATION_TOL = 1e-12  # rotation-matrix entries (orthonormality, Cayley vs Rodrigues)
TILTED_MIN_ANGLE_DEG = 60.0  # deg: some SP of the tilted set is rotated beyond theta_R_max
OTHER_PAYLOAD_MASS = 12.5  # kg, not the config's 5 kg
OTHER_PAYLOAD_POINT = np.array([0.04, -0.03, 0.11])  # m, end-effector frame, not the origin


# --- symbolic functions, built once -------------------------------------------


def pose_symbols(name):
    return ca.SX.sym(f"R_{name}", 3, 3), ca.SX.sym(f"p_{name}", 3, 1)


def pose_values(T):
    return T[:3, :3], T[:3, 3].reshape(3, 1)


@pytest.fixture(scope="module")
def sp_functions(config):
    """Per SP index: f(Rb, pb, Rt, pt) -> (b, L, margins in sp_margins' order)."""
    out = {}
    for i in range(config.num_sps):
        bottom, top = pose_symbols("b"), pose_symbols("t")
        b, L = symbolic.sp_legs(config.sp(i), bottom, top)
        cons = symbolic.sp_constraints(config.sp(i), bottom, top)
        names = list(cons)
        f = ca.Function(f"sp{i}", [*bottom, *top], [b, L, *[cons[k] for k in names]])
        out[i] = (f, names)
    return out


def loads_function(config, payload_mass, payload_point):
    """f(R_0, p_0, ..., R_N, p_N[, mass, point]) -> (W_0..W_{N-1}, Jt_0..Jt_{N-1})."""
    plates = [pose_symbols(str(k)) for k in range(config.num_sps + 1)]
    inputs = [s for pose in plates for s in pose]
    if payload_mass is None:
        payload_mass, payload_point = ca.SX.sym("m"), ca.SX.sym("v", 3, 1)
        inputs += [payload_mass, payload_point]
    W, Jt = symbolic.sp_loads_and_jacobians(config, plates, payload_mass, payload_point)
    return ca.Function("loads", inputs, [*W, *Jt])


@pytest.fixture(scope="module")
def loads_symbolic_payload(config):
    return loads_function(config, None, None)


@pytest.fixture(scope="module")
def loads_other_payload(config):
    return loads_function(config, OTHER_PAYLOAD_MASS, ca.DM(OTHER_PAYLOAD_POINT))


def plate_args(plates):
    return [a for T in plates for a in pose_values(T)]


# --- stacks ---------------------------------------------------------------------


def random_stacks(random_valid_stack, seed):
    rng = np.random.default_rng(seed)
    return [random_valid_stack(rng) for _ in range(N_STACKS)]


def tilted_stacks(config):
    """Same-SP stacks (both tries) of Extreme goals: large per-SP rotations, often invalid."""
    stacks, _ = datasets.generate(config, "extreme", N_TILTED_GOALS, seed=3)
    out = [t.T_base_plate for goal, _ in stacks for t in same_sp_tries(config, goal)]
    # And one strongly tilted stack by hand: 40 deg about a horizontal axis per SP.
    R = rotvec_to_matrix(math.radians(40.0) * np.array([0.6, 0.8, 0.0]))
    out.append(
        compose(np.repeat(make_transform(R, [0.1, -0.05, 0.45])[None], config.num_sps, axis=0))
    )
    return out


def rotation_angle_deg(R):
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def test_tilted_stacks_are_strongly_rotated(config):
    """The tilted set really exercises large rotations (guards the fixture, not the module)."""
    angles = [
        rotation_angle_deg(T[:3, :3])
        for plates in tilted_stacks(config)
        for T in decompose(plates)
    ]
    assert max(angles) >= TILTED_MIN_ANGLE_DEG


@pytest.fixture(params=["random", "tilted"])
def stacks(request, config, random_valid_stack):
    if request.param == "random":
        return random_stacks(random_valid_stack, seed=11)
    return tilted_stacks(config)


# --- per-SP legs and constraints --------------------------------------------------


def test_stacks_cover_even_and_odd_sps(config):
    assert config.num_sps >= 2  # SP 0 (even) and SP 1 (odd, rotated joint tables) both exist
    assert not np.allclose(config.sp(0).joints_bottom, config.sp(1).joints_bottom)


def test_sp_legs_match_numpy(config, sp_functions, stacks):
    for plates in stacks:
        bottom, top = leg_joints(config, plates)
        rel = decompose(plates)
        for i in range(config.num_sps):
            f, _ = sp_functions[i]
            b, L = (
                np.asarray(v) for v in f(*pose_values(plates[i]), *pose_values(plates[i + 1]))[:2]
            )
            np.testing.assert_allclose(b, bottom[i], rtol=0, atol=POSITION_TOL)
            np.testing.assert_allclose(L, top[i] - bottom[i], rtol=0, atol=POSITION_TOL)
            # Same legs as kinematics.leg_vectors (SP frame), rotated into the base frame.
            L_sp = leg_vectors(config.sp(i), rel[i])
            np.testing.assert_allclose(L, L_sp @ plates[i][:3, :3].T, rtol=0, atol=POSITION_TOL)


def test_sp_constraints_match_margins(config, sp_functions, stacks):
    for plates in stacks:
        rel = decompose(plates)
        for i in range(config.num_sps):
            f, names = sp_functions[i]
            values = f(*pose_values(plates[i]), *pose_values(plates[i + 1]))[2:]
            expected = sp_margins(config.sp(i), rel[i])
            assert set(names) == set(expected)
            for name, v in zip(names, values):
                np.testing.assert_allclose(
                    np.asarray(v).ravel(),
                    expected[name],
                    rtol=0,
                    atol=MARGIN_TOL,
                    err_msg=f"SP {i} {name}",
                )


def test_tilted_stacks_include_violations(config):
    """Parity must hold where constraints are violated too: the tilted set has some."""
    margins = [
        m
        for plates in tilted_stacks(config)
        for i, T in enumerate(decompose(plates))
        for m in sp_margins(config.sp(i), T).values()
    ]
    assert min(float(np.min(m)) for m in margins) < 0


# --- loads, Jacobians and leg forces -------------------------------------------------


def check_loads(config, W_sym, Jt_sym, plates):
    n = config.num_sps
    W = np.array([np.asarray(w).ravel() for w in W_sym])
    W_ref = sp_wrenches(config, plates)
    np.testing.assert_allclose(W, W_ref, rtol=0, atol=WRENCH_REL_TOL * np.max(np.abs(W_ref)))
    bottom, top = leg_joints(config, plates)
    Jt = np.array([np.asarray(j) for j in Jt_sym])
    for i in range(n):
        np.testing.assert_allclose(
            Jt[i], leg_jacobian(bottom[i], top[i]), rtol=0, atol=JACOBIAN_TOL
        )
    tau = np.linalg.solve(Jt, -W[..., None])[..., 0]
    np.testing.assert_allclose(tau, leg_forces(config, plates), rtol=0, atol=FORCE_TOL)


def test_loads_match_statics_config_payload(config, loads_symbolic_payload, stacks):
    n = config.num_sps
    for plates in stacks:
        out = loads_symbolic_payload(
            *plate_args(plates), config.payload_mass, config.payload_point.reshape(3, 1)
        )
        check_loads(config, out[:n], out[n:], plates)


def test_loads_match_statics_other_payload(
    config, loads_symbolic_payload, loads_other_payload, stacks
):
    n = config.num_sps
    other = config.replace(payload_mass=OTHER_PAYLOAD_MASS, payload_point=OTHER_PAYLOAD_POINT)
    for plates in stacks:
        # The payload as numbers baked into the expressions ...
        out = loads_other_payload(*plate_args(plates))
        check_loads(other, out[:n], out[n:], plates)
        # ... and as parameters of the symbolic-payload function.
        out = loads_symbolic_payload(
            *plate_args(plates), OTHER_PAYLOAD_MASS, OTHER_PAYLOAD_POINT.reshape(3, 1)
        )
        check_loads(other, out[:n], out[n:], plates)


def test_other_payload_changes_forces(config, random_valid_stack):
    """The other payload is a real change: the forces differ (else the test above is idle)."""
    plates = random_valid_stack(np.random.default_rng(5))
    other = config.replace(payload_mass=OTHER_PAYLOAD_MASS, payload_point=OTHER_PAYLOAD_POINT)
    assert np.max(np.abs(leg_forces(other, plates) - leg_forces(config, plates))) > 1.0


# --- Cayley rotation ------------------------------------------------------------------

N_GIBBS = 50  # random Gibbs vectors
GIBBS_SCALES = (1e-6, 0.1, 1.0, 10.0, 1e3)  # |w|: angle 2 atan(|w|) from ~0 to nearly pi


@pytest.fixture(scope="module")
def cayley_function():
    w = ca.SX.sym("w", 3)
    return ca.Function("cayley", [w], [symbolic.cayley(w)])


def gibbs_vectors():
    rng = np.random.default_rng(21)
    out = [np.zeros(3)]
    for scale in GIBBS_SCALES:
        for _ in range(N_GIBBS // len(GIBBS_SCALES)):
            axis = rng.normal(size=3)
            out.append(scale * rng.uniform(0.5, 2.0) * axis / np.linalg.norm(axis))
    return out


def test_cayley_is_rotation_with_half_tangent_angle(cayley_function):
    for w in gibbs_vectors():
        R = np.asarray(cayley_function(w))
        np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=ROTATION_TOL)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=ROTATION_TOL)
        norm = np.linalg.norm(w)
        rotvec = np.zeros(3) if norm == 0 else 2 * math.atan(norm) * w / norm
        np.testing.assert_allclose(
            R, rotvec_to_matrix(rotvec), rtol=0, atol=ROTATION_TOL, err_msg=f"w={w}"
        )


def test_numpy_cayley_twin_matches(cayley_function):
    for w in gibbs_vectors():
        np.testing.assert_allclose(
            cayley(w), np.asarray(cayley_function(w)), rtol=0, atol=ROTATION_TOL
        )
