"""Payload identification (core.payload_id): the regressor, the fit and what it can see, the
holds of a recording, the identification goals."""

import math

import numpy as np
import pytest

from assembler_ros.core.chain import decompose
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.payload_id import (
    AXIS_TOL,
    MIN_TILT,
    HeldPose,
    held_poses,
    identification_goals,
    identify_payload,
    payload_regressor,
    payload_unit_wrenches,
    unseen_directions,
)
from assembler_ros.core.statics import gravity_wrench, leg_forces
from assembler_ros.core.transforms import (
    apply,
    make_transform,
    matrix_to_rotvec,
    rotvec_to_matrix,
    taa_to_transform,
)

N_POSES = 5
AFFINE_REL_TOL = 1e-12  # of the largest leg force: b + A theta is the statics, to rounding
EXACT_MASS_TOL = 1e-9  # kg, noise-free readings
EXACT_COM_TOL = 1e-9  # m, noise-free readings
NOISE = 0.2  # N, one reading's sigma (the simulator's force_noise_std)
READINGS = 50  # per hold (1 s of /joint_states at 50 Hz)
TRIALS = 60  # noisy identifications for the coverage check
COVERAGE_MIN = 0.85  # of trials within 2 sigma (95 % expected; 60 trials: 85 % is 3 sigma low)
Z_MAX = 5.0  # sigma: no trial's error beyond this
HOLD_RATE = 50.0  # Hz of a synthetic recording
LENGTH_TOL = 1e-9  # m, FK of a hold's mean lengths against the stack that made them
MEAN_FORCE_TOL = 5 * NOISE / math.sqrt(READINGS)  # N, a hold's mean against the true force
TRUE_MASS, TRUE_COM = 4.0, np.array([0.06, -0.03, 0.12])  # kg, m (end-effector frame)


def _with_payload(config, mass=TRUE_MASS, com=TRUE_COM):
    return config.replace(payload_mass=mass, payload_point=com)


def _held(config, plates, rng=None, noise=NOISE, readings=READINGS, truth=None):
    """A HeldPose at ``plates``: the statics under ``truth`` (default the true payload),
    the mean of ``readings`` readings with Gaussian noise ``noise`` when rng is given."""
    f = leg_forces(truth or _with_payload(config), plates)
    if rng is not None:
        f = f + rng.normal(0.0, noise / math.sqrt(readings), f.shape)
    return HeldPose(plates, f, np.full(f.shape, noise), readings)


def _tilted(plates, axis, angle):
    """The stack with its top SP turned about ``axis`` (base frame) at the end effector: the
    end effector's orientation changes, its position does not."""
    out = plates.copy()
    out[-1] = make_transform(
        rotvec_to_matrix(angle * np.asarray(axis)) @ plates[-1][:3, :3], plates[-1][:3, 3]
    )
    return out


# --- (a) the regressor ----------------------------------------------------------


def test_unit_wrenches_sum_to_the_payloads_gravity_wrench(config, random_valid_stack):
    rng = np.random.default_rng(1)
    T = random_valid_stack(rng)[-1]
    w = payload_unit_wrenches(T, config.gravity)
    theta = np.concatenate([[TRUE_MASS], TRUE_MASS * TRUE_COM])
    np.testing.assert_allclose(
        w @ theta, gravity_wrench(TRUE_MASS, apply(T, TRUE_COM), config.gravity), atol=1e-12
    )


def test_forces_are_b_plus_a_theta_for_any_payload(config, random_valid_stack):
    """b is the massless statics, b + A theta the statics with that payload."""
    rng = np.random.default_rng(2)
    for _ in range(N_POSES):
        plates = random_valid_stack(rng)
        b, A = payload_regressor(config, plates)
        assert b.shape == (6 * config.num_sps,) and A.shape == (6 * config.num_sps, 4)
        np.testing.assert_array_equal(
            b, leg_forces(config.replace(payload_mass=0.0), plates).ravel()
        )
        mass, com = rng.uniform(0.5, 10.0), rng.uniform(-0.2, 0.2, 3)
        expected = leg_forces(_with_payload(config, mass, com), plates).ravel()
        np.testing.assert_allclose(
            b + A @ np.concatenate([[mass], mass * com]),
            expected,
            rtol=0,
            atol=AFFINE_REL_TOL * np.abs(expected).max(),
        )


def test_the_configured_payload_does_not_enter_the_regressor(config, random_valid_stack):
    plates = random_valid_stack(np.random.default_rng(3))
    for a, b in zip(
        payload_regressor(config, plates), payload_regressor(_with_payload(config), plates)
    ):
        np.testing.assert_array_equal(a, b)


# --- (b) what the poses can see ---------------------------------------------------


def test_one_orientation_leaves_com_along_gravity_unseen(config, random_valid_stack):
    T = random_valid_stack(np.random.default_rng(4))[-1]
    (u,) = unseen_directions(np.array([T, T]), config.gravity)
    d = T[:3, :3].T @ config.gravity / np.linalg.norm(config.gravity)
    assert abs(abs(u @ d) - 1.0) < 1e-12
    assert u[np.abs(u).argmax()] > 0  # signed: its largest component positive


@pytest.mark.parametrize("factor, unseen", [(0.5, 1), (2.0, 0)])
def test_a_tilt_beyond_min_tilt_sees_every_direction(config, factor, unseen):
    T = config.rest_plates()[-1]
    tilted = make_transform(rotvec_to_matrix([factor * MIN_TILT, 0.0, 0.0]) @ T[:3, :3], T[:3, 3])
    assert len(unseen_directions(np.array([T, tilted]), config.gravity)) == unseen


def test_identification_goals_keep_the_position_and_tilt_about_horizontal_axes(config):
    T = taa_to_transform([0.2, -0.1, 1.8, 0.3, -0.2, 0.1])
    tilt = 0.3
    goals = identification_goals(T, tilt)
    assert goals.shape == (3, 6)
    np.testing.assert_allclose(goals[:, :3], np.tile(T[:3, 3], (3, 1)), atol=1e-15)
    np.testing.assert_allclose(goals[0, 3:], matrix_to_rotvec(T[:3, :3]), atol=1e-12)
    axes = []
    for goal in goals[1:]:
        turn = matrix_to_rotvec(taa_to_transform(goal)[:3, :3] @ T[:3, :3].T)
        assert np.linalg.norm(turn) == pytest.approx(tilt, abs=1e-12)
        axes.append(turn / tilt)
        assert abs(axes[-1] @ config.gravity) < 1e-12  # horizontal
    assert abs(axes[0] @ axes[1]) < 1e-12  # two different (perpendicular) axes
    poses = np.array([taa_to_transform(g) for g in goals])
    assert len(unseen_directions(poses, config.gravity)) == 0


def test_identification_goals_follow_gravity_and_refuse_bad_tilts():
    g = np.array([1.0, 0.0, 0.0])
    goals = identification_goals(np.eye(4), 0.2, gravity=g)
    for goal in goals[1:]:
        assert abs(goal[3:] @ g) < 1e-12
    for tilt in (0.0, -0.1, 2.0, math.nan):
        with pytest.raises(ValueError, match="tilt"):
            identification_goals(np.eye(4), tilt)
    with pytest.raises(ValueError, match="end-effector pose"):
        identification_goals(np.full((4, 4), np.nan))


# --- (c) the fit ---------------------------------------------------------------


def test_noise_free_readings_at_three_tilts_give_the_payload_exactly(config, random_valid_stack):
    plates = random_valid_stack(np.random.default_rng(5))
    held = [
        _held(config, _tilted(plates, axis, 0.3)) for axis in ([0, 0, 1], [1, 0, 0], [0, 1, 0])
    ]
    e = identify_payload(config, held)
    assert e.ok and e.poses == 3 and e.samples == 3 * READINGS
    assert e.mass == pytest.approx(TRUE_MASS, abs=EXACT_MASS_TOL)
    np.testing.assert_allclose(e.com, TRUE_COM, atol=EXACT_COM_TOL)
    assert e.identified.all() and e.unobservable.shape == (0, 3)
    assert np.all(np.isfinite(e.com_std)) and e.residual_rms < 1e-9
    assert "mass 4.0000" in e.message and "not identified" not in e.message


def test_stated_sigmas_cover_the_errors_of_noisy_readings(config, random_valid_stack):
    """Over many noisy identifications the truth lies within 2 sigma about 95 % of the
    time, for the mass and each com component: the covariance is honest."""
    rng = np.random.default_rng(6)
    z = []
    for _ in range(TRIALS):
        plates = random_valid_stack(rng)
        held = [
            _held(config, _tilted(plates, axis, 0.3), rng)
            for axis in ([0, 0, 1], [1, 0, 0], [0, 1, 0])
        ]
        e = identify_payload(config, held)
        assert e.ok and e.identified.all()
        z.append(
            np.concatenate([[(e.mass - TRUE_MASS) / e.mass_std], (e.com - TRUE_COM) / e.com_std])
        )
    z = np.abs(np.array(z))
    assert np.all(np.mean(z <= 2.0, axis=0) >= COVERAGE_MIN), np.mean(z <= 2.0, axis=0)
    assert z.max() < Z_MAX


def test_a_model_worse_than_the_noise_widens_the_sigmas(config, random_valid_stack):
    """Readings off by more than their stated noise: the covariance grows by the reduced
    chi-square, and the message says the fit is worse than the noise."""
    rng = np.random.default_rng(7)
    plates = random_valid_stack(rng)
    poses = [_tilted(plates, axis, 0.3) for axis in ([0, 0, 1], [1, 0, 0], [0, 1, 0])]
    clean = identify_payload(config, [_held(config, p, rng) for p in poses])
    off = [_held(config, p, rng) for p in poses]
    off = [
        HeldPose(h.T_base_plate, h.forces + rng.normal(0, 1.0, h.forces.shape), h.std, h.samples)
        for h in off
    ]
    worse = identify_payload(config, off)
    assert worse.mass_std > 5 * clean.mass_std
    assert (
        "x the readings' noise" in worse.message and "x the readings' noise" not in clean.message
    )


def test_one_orientation_takes_com_along_gravity_from_the_prior(config):
    """The rest stack (end effector level): z is unseen, x and y identified, z the prior's."""
    rest = config.rest_plates()
    prior = np.array([0.01, 0.02, 0.25])
    e = identify_payload(config, [_held(config, rest)] * 2, prior_point=prior)
    assert e.ok
    np.testing.assert_allclose(e.unobservable, [[0.0, 0.0, 1.0]], atol=1e-12)
    assert e.identified.tolist() == [True, True, False]
    np.testing.assert_allclose(e.com[:2], TRUE_COM[:2], atol=EXACT_COM_TOL)
    assert e.com[2] == prior[2] and math.isnan(e.com_std[2])
    assert e.mass == pytest.approx(TRUE_MASS, abs=EXACT_MASS_TOL)
    assert "not identified" in e.message and "one tilt" in e.message
    # without a prior point: the description's payload point
    default = identify_payload(_with_payload(config, 1.0, [0.0, 0.0, 0.07]), [_held(config, rest)])
    assert default.com[2] == 0.07


def test_an_oblique_unseen_direction_keeps_the_readings_across_it(config, random_valid_stack):
    """A tilted end effector at one orientation: every component that leans on the unseen
    direction is not identified, the estimate is the prior along it and fits the readings."""
    plates = _tilted(config.rest_plates(), [1, 1, 0] / np.sqrt(2), 0.4)
    prior = np.array([0.0, 0.0, 0.05])
    e = identify_payload(config, [_held(config, plates)], prior_point=prior)
    (u,) = e.unobservable
    assert e.identified.tolist() == [bool(abs(x) <= AXIS_TOL) for x in u]
    assert not e.identified.all()
    assert e.com @ u == pytest.approx(prior @ u, abs=1e-12)
    seen = TRUE_COM - (TRUE_COM @ u) * u
    np.testing.assert_allclose(e.com - (e.com @ u) * u, seen, atol=EXACT_COM_TOL)


def test_no_payload_is_reported_as_none_with_the_prior_com(config):
    rest = config.rest_plates()
    poses = [_tilted(rest, axis, 0.3) for axis in ([0, 0, 1], [1, 0, 0], [0, 1, 0])]
    rng = np.random.default_rng(8)
    e = identify_payload(
        config, [_held(config, p, rng, truth=_with_payload(config, 0.0)) for p in poses]
    )
    assert e.ok and e.mass == 0.0 and "(taken as 0 kg)" in e.message
    assert not e.identified.any() and np.all(np.isnan(e.com_std))
    np.testing.assert_array_equal(e.com, config.payload_point)
    assert "distinguishable from none" in e.message


def test_a_negative_mass_is_refused(config):
    rest = config.rest_plates()
    b, A = payload_regressor(config, rest)
    forces = (b - 5.0 * A[:, 0]).reshape(config.num_sps, 6)  # -5 kg at the end-effector origin
    e = identify_payload(config, [HeldPose(rest, forces, np.full(forces.shape, NOISE), READINGS)])
    assert e.status == "refused" and math.isnan(e.mass)
    assert "negative" in e.message


def test_no_poses_are_refused_and_malformed_poses_named(config):
    e = identify_payload(config, [])
    assert e.status == "refused" and not e.ok and "no held poses" in e.message
    rest = config.rest_plates()
    good = _held(config, rest)
    bad = {
        "T_base_plate": HeldPose(rest[:-1], good.forces, good.std, 1),
        "forces": HeldPose(rest, np.full((4, 6), np.nan), good.std, 1),
        "std": HeldPose(rest, good.forces, -good.std, 1),
        "samples": HeldPose(rest, good.forces, good.std, 0),
    }
    for field, held in bad.items():
        with pytest.raises(ValueError, match=f"held pose 1: {field}"):
            identify_payload(config, [good, held])
    with pytest.raises(ValueError, match="prior point"):
        identify_payload(config, [good], prior_point=[0.0, np.nan, 0.0])


def test_the_document_is_plain_json_without_nan(config):
    import json

    rest = config.rest_plates()
    held = [
        HeldPose(h.T_base_plate, h.forces, h.std, h.samples, (1.0, 2.0))
        for h in [_held(config, rest)]
    ]
    doc = identify_payload(config, held).to_document(held)
    text = json.dumps(doc, allow_nan=False)
    assert json.loads(text)["com_std_m"][2] is None
    assert doc["holds"] == [
        {
            "t_start": 1.0,
            "t_end": 2.0,
            "samples": READINGS,
            "end_effector": pytest.approx(list(rest[-1][:3, 3]) + [0.0] * 3),
        }
    ]


# --- (d) holds of a recording ---------------------------------------------------


def _recording(config, stacks, seconds, rng, offsets=None, move=0.5):
    """(stamps, lengths, forces) at HOLD_RATE: each stack held ``seconds`` s with noisy
    readings of its true forces (+ ``offsets``), a linear leg move of ``move`` s between."""
    L, F = [], []
    n_legs = 6 * config.num_sps
    zero = np.zeros(n_legs) if offsets is None else offsets
    truth = _with_payload(config)
    prev = None
    for plates in stacks:
        lengths = chain_leg_lengths(config, plates).ravel()
        forces = leg_forces(truth, plates).ravel()
        if prev is not None:
            for s in np.linspace(0, 1, int(move * HOLD_RATE), endpoint=False)[1:]:
                L.append((1 - s) * prev[0] + s * lengths)
                F.append((1 - s) * prev[1] + s * forces + zero)
        for _ in range(int(seconds * HOLD_RATE)):
            L.append(lengths)
            F.append(forces + zero + rng.normal(0.0, NOISE, n_legs))
        prev = lengths, forces
    return np.arange(len(L)) / HOLD_RATE, np.array(L), np.array(F)


def test_holds_are_cut_settled_averaged_and_solved(config, random_valid_stack):
    rng = np.random.default_rng(9)
    stacks = [random_valid_stack(rng) for _ in range(3)]
    offsets = rng.normal(0.0, 2.0, 6 * config.num_sps)
    t, L, F = _recording(config, stacks, 2.0, rng, offsets)
    holds = held_poses(config, t, L, F, offsets=offsets, settle=0.5)
    assert len(holds) == 3
    for h, plates in zip(holds, stacks):
        assert h.samples == round(1.5 * HOLD_RATE)  # 2 s held, 0.5 s settled
        assert h.span[1] - h.span[0] == pytest.approx(1.5 - 1 / HOLD_RATE)
        np.testing.assert_allclose(
            chain_leg_lengths(config, h.T_base_plate),
            chain_leg_lengths(config, plates),
            atol=LENGTH_TOL,
        )
        np.testing.assert_allclose(decompose(h.T_base_plate), decompose(plates), atol=1e-8)
        np.testing.assert_allclose(
            h.forces, leg_forces(_with_payload(config), plates), atol=MEAN_FORCE_TOL
        )
        assert np.all(np.abs(h.std / NOISE - 1) < 0.5)
    e = identify_payload(config, holds)
    assert e.ok and abs(e.mass - TRUE_MASS) < Z_MAX * e.mass_std


def test_short_holds_and_motion_give_no_hold(config, random_valid_stack):
    rng = np.random.default_rng(10)
    stacks = [random_valid_stack(rng) for _ in range(2)]
    t, L, F = _recording(config, stacks, 0.9, rng)  # 0.4 s after a 0.5 s settle
    assert held_poses(config, t, L, F, settle=0.5, min_duration=0.5) == []
    assert len(held_poses(config, t, L, F, settle=0.2, min_duration=0.5)) == 2
    ramp = np.linspace(0.0, 0.01, 200)[:, None] + L[0]  # 10 mm over 4 s, no hold in it
    assert held_poses(config, np.arange(200) / HOLD_RATE, ramp, np.zeros((200, 24))) == []


def test_a_malformed_recording_is_named(config):
    rest = chain_leg_lengths(config, config.rest_plates()).ravel()
    t, L, F = np.arange(3.0), np.tile(rest, (3, 1)), np.zeros((3, 24))
    with pytest.raises(ValueError, match="stamps must increase: reading 2"):
        held_poses(config, np.array([0.0, 1.0, 1.0]), L, F)
    F_bad = F.copy()
    F_bad[1, 5] = np.nan
    with pytest.raises(ValueError, match=r"forces: reading \(1, 5\) is not finite"):
        held_poses(config, t, L, F_bad)
    with pytest.raises(ValueError, match="lengths: expected shape"):
        held_poses(config, t, L[:, :6], F)
    with pytest.raises(ValueError, match="offsets: expected shape"):
        held_poses(config, t, L, F, offsets=np.zeros(6))
    with pytest.raises(ValueError, match="settle must be finite"):
        held_poses(config, t, L, F, settle=-1.0)
    with pytest.raises(ValueError, match="no pose has its leg lengths"):
        impossible = L.copy()
        impossible[:, 0] += 0.5  # half a metre longer than its neighbour: no pose has that
        held_poses(config, t, impossible, F, settle=0.0, min_duration=0.0)
