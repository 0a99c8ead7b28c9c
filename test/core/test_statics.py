"""Static leg forces (assembler_ros.core.statics) against NOTES.md and mechanics."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.kinematics import leg_lengths
from assembler_ros.core.statics import (
    external_wrenches,
    gravity_wrench,
    leg_forces,
    leg_joints,
    sp_wrenches,
    wrench_in_frame,
)
from assembler_ros.core.transforms import apply, inverse, make_transform, taa_to_transform

FORCE_TOL = 1e-4  # N, NOTES.md reference precision (4 decimals)
BALANCE_REL_TOL = 1e-9  # free-body residual / (total weight, total weight x LEVER)
LEVER = 1.0  # m, moment scale of the stack (about 2 m tall)
VIRTUAL_WORK_REL_TOL = 1e-6  # central differences with FD_STEP
FD_STEP = 1e-6  # m and rad, size of the virtual displacement
INVARIANCE_REL_TOL = 1e-9  # leg forces after a rigid rotation of stack and gravity
N_POSES = 20  # random valid stacks per property

# NOTES.md, one SP alone with the 5 kg payload at its top-plate origin (legs 1..6 -> 0..5).
SINGLE_SP_REFERENCE = {
    (0.0, 0.0, 0.5069351, 0.0, 0.0, 0.0): [21.7828, 21.7828, 21.7833, 21.7828, 21.7828, 21.7833],
    (0.03, -0.02, 0.49, 0.08, -0.05, 0.10): [29.9175, 37.4424, 5.7734, 12.5500, 40.2632, 4.4142],
    (-0.06, 0.04, 0.46, -0.15, 0.20, -0.10): [
        8.9096,
        -13.4023,
        55.9866,
        38.1537,
        -13.0680,
        52.5088,
    ],
}
REST_STACK_MAX_FORCE = [104.2232, 76.7432, 49.2633, 21.7833]  # N, SP 0..3
REST_STACK_BASE_LOAD = 699.2568  # N


def unit_leg_vectors(config, plates):
    bottom, top = leg_joints(config, plates)
    u = top - bottom
    return bottom, top, u / np.linalg.norm(u, axis=2, keepdims=True)


# --- (a) reference figures ----------------------------------------------------


@pytest.mark.parametrize("taa", SINGLE_SP_REFERENCE, ids=["rest", "pose1", "pose2"])
def test_single_sp_reference_forces(config, taa):
    one = config.replace(num_sps=1, plate_masses=np.array([7.235, 7.235]))
    plates = compose(taa_to_transform(np.array(taa))[None])
    forces = leg_forces(one, plates)
    assert forces.shape == (1, 6)
    np.testing.assert_allclose(forces[0], SINGLE_SP_REFERENCE[taa], rtol=0, atol=FORCE_TOL)


def test_rest_stack_reference_forces(config):
    plates = config.rest_plates()
    forces = leg_forces(config, plates)
    np.testing.assert_allclose(
        np.abs(forces).max(axis=1), REST_STACK_MAX_FORCE, rtol=0, atol=FORCE_TOL
    )
    assert np.all(forces > 0)  # everything in compression at rest

    g = np.linalg.norm(config.gravity)
    total_mass = config.plate_masses.sum() + config.payload_mass
    total_mass += 6 * config.num_sps * (config.motor_mass + config.shaft_mass)
    assert total_mass * g == pytest.approx(REST_STACK_BASE_LOAD, abs=FORCE_TOL)
    _, _, u = unit_leg_vectors(config, plates)
    on_base = forces[0] @ u[0, :, 2] + (6 * config.motor_mass + config.plate_masses[0]) * g
    assert on_base == pytest.approx(REST_STACK_BASE_LOAD, abs=FORCE_TOL)


# --- (b) free-body balance of every plate -------------------------------------


def plate_loads(config, plates, forces, k):
    """(point, force) pairs acting on plate k >= 1, written from the model's definitions."""
    g = config.gravity
    bottom, top, u = unit_leg_vectors(config, plates)
    loads = [(plates[k][:3, 3], config.plate_masses[k] * g)]
    below = k - 1  # SP whose top plate this is
    for j in range(6):
        loads.append(
            (top[below, j], forces[below, j] * u[below, j])
        )  # leg pushes plate up along +u
        loads.append((top[below, j] - config.shaft_cog * u[below, j], config.shaft_mass * g))
    if k < config.num_sps:  # SP k stands on this plate
        for j in range(6):
            loads.append((bottom[k, j], -forces[k, j] * u[k, j]))
            loads.append((bottom[k, j] + config.motor_cog * u[k, j], config.motor_mass * g))
    else:
        R, p = plates[k][:3, :3], plates[k][:3, 3]
        loads.append((R @ config.payload_point + p, config.payload_mass * g))
    return loads


@pytest.mark.parametrize(
    "payload_point", [[0.0, 0.0, 0.0], [0.12, -0.05, 0.3]], ids=["origin", "offset"]
)
def test_every_plate_is_in_equilibrium(config, random_valid_stack, payload_point):
    cfg = config.replace(payload_point=np.array(payload_point))
    rng = np.random.default_rng(31)
    weight = np.linalg.norm(cfg.gravity) * (cfg.plate_masses.sum() + cfg.payload_mass)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng, cfg)
        forces = leg_forces(cfg, plates)
        for k in range(1, cfg.num_sps + 1):
            loads = plate_loads(cfg, plates, forces, k)
            F = sum(f for _, f in loads)
            M = sum(np.cross(p, f) for p, f in loads)
            assert np.linalg.norm(F) < BALANCE_REL_TOL * weight, k
            assert np.linalg.norm(M) < BALANCE_REL_TOL * weight * LEVER, k


# --- (c) virtual work ----------------------------------------------------------


def displace(T, xi, eps):
    """Left-compose the global twist eps * (omega, v) about the base origin."""
    R = Rotation.from_rotvec(eps * xi[:3]).as_matrix()
    return make_transform(R, eps * xi[3:]) @ T


def test_virtual_work(config, random_valid_stack):
    rng = np.random.default_rng(32)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng)
        forces = leg_forces(config, plates)
        W = sp_wrenches(config, plates)
        for i in range(config.num_sps):
            xi = rng.normal(size=6)
            moved = []
            for eps in (FD_STEP, -FD_STEP):
                p = plates.copy()
                p[i + 1] = displace(plates[i + 1], xi, eps)
                moved.append(leg_lengths(config.sp(i), decompose(p)[i]))
            dl = (moved[0] - moved[1]) / (2 * FD_STEP)
            work = forces[i] @ dl
            scale = np.linalg.norm(W[i]) * np.linalg.norm(xi)
            assert abs(work + W[i] @ xi) < VIRTUAL_WORK_REL_TOL * scale, i


# --- (d) rotation invariance, (e) payload scaling ------------------------------


def test_rotating_stack_and_gravity_leaves_forces_unchanged(config, random_valid_stack):
    rng = np.random.default_rng(33)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng)
        Q = Rotation.random(random_state=rng).as_matrix()
        rotated = np.einsum("ij,njk->nik", make_transform(Q, np.zeros(3)), plates)
        f0 = leg_forces(config, plates)
        f1 = leg_forces(config.replace(gravity=Q @ config.gravity), rotated)
        np.testing.assert_allclose(f1, f0, rtol=0, atol=INVARIANCE_REL_TOL * np.abs(f0).max())


def test_forces_are_affine_in_payload_mass(config, random_valid_stack):
    rng = np.random.default_rng(34)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng)
        f0, f5, f10 = (
            leg_forces(config.replace(payload_mass=m), plates) for m in (0.0, 5.0, 10.0)
        )
        np.testing.assert_allclose(
            f10 - f5, f5 - f0, rtol=0, atol=INVARIANCE_REL_TOL * np.abs(f10).max()
        )
        assert np.abs(f10 - f5).max() > 1.0  # N: the payload does load the legs


# --- (f) external wrenches: forward and inverse --------------------------------


def test_a_payload_is_an_external_wrench_on_the_end_effector(config, random_valid_stack):
    """leg_forces with E = the payload's gravity wrench on plate N equals the payload model."""
    rng = np.random.default_rng(35)
    free = config.replace(payload_mass=0.0)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng)
        E = np.zeros((config.num_sps, 6))
        E[-1] = gravity_wrench(
            config.payload_mass, apply(plates[-1], config.payload_point), config.gravity
        )
        np.testing.assert_allclose(
            leg_forces(free, plates, E),
            leg_forces(config, plates),
            rtol=0,
            atol=INVARIANCE_REL_TOL * np.abs(leg_forces(config, plates)).max(),
        )


def test_external_wrenches_invert_leg_forces(config, random_valid_stack):
    """Residuals made by random plate wrenches map back to the same wrenches (every plate)."""
    rng = np.random.default_rng(36)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng)
        E = rng.normal(scale=[5, 5, 5, 30, 30, 30], size=(config.num_sps, 6))
        residual = leg_forces(config, plates, E) - leg_forces(config, plates)
        np.testing.assert_allclose(
            external_wrenches(config, plates, residual), E, rtol=0, atol=1e-9 * 30
        )
    assert np.allclose(external_wrenches(config, plates, np.zeros((config.num_sps, 6))), 0)


def test_wrench_in_frame_is_the_same_load(config, random_valid_stack):
    """A force f at point c: in frame F it is R^T f at R^T (c - p), moment about F's origin."""
    rng = np.random.default_rng(37)
    T = random_valid_stack(rng)[-1]
    c, f = rng.normal(size=3), rng.normal(size=3)
    local = wrench_in_frame(T, np.concatenate([np.cross(c, f), f]))
    c_F = apply(inverse(T), c)
    np.testing.assert_allclose(
        local, np.concatenate([np.cross(c_F, T[:3, :3].T @ f), T[:3, :3].T @ f]), atol=1e-12
    )
