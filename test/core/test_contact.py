"""Contact detection (assembler_ros.core.contact) on synthetic end-effector forces: a force
that starts during a motion trips it after hold_time, a constant payload mismatch never
does, and the reference is the mean over the last still_time at rest."""

import numpy as np

from assembler_ros.core.contact import ContactDetector, ContactSettings
from assembler_ros.core.statics import external_wrenches, leg_forces

RATE = 50.0  # Hz, the leg driver's joint states
T0 = 1.7e9  # s, epoch stamps
FORCE_NOISE = 0.5  # N, per component: an end-effector force from 6 residuals of 0.2 N
SETTINGS = ContactSettings(enabled=True, force_threshold=20.0, hold_time=0.03, still_time=0.3)
REF_TOL = 5 * FORCE_NOISE / np.sqrt(15)  # N: the mean of 15 samples (0.3 s), 5 std errors
WRENCH_TOL = 1e-9  # N: the inverse of leg_forces' external input


def run(detector, forces, still, t0=0.0, settings=SETTINGS):
    """Reports of one sample per force (K, 3) at RATE from t0; still (K,) bools."""
    return [
        detector.update(T0 + t0 + k / RATE, f, bool(s), settings)
        for k, (f, s) in enumerate(zip(forces, still))
    ]


def noisy(rng, mean, k):
    return np.asarray(mean, dtype=float) + rng.normal(0.0, FORCE_NOISE, (k, 3))


def test_no_reference_until_the_robot_has_held_still(config):
    d = ContactDetector()
    rng = np.random.default_rng(1)
    moving = run(d, noisy(rng, [0, 0, -29.4], 20), np.zeros(20))
    assert all(r.status == "no reference" for r in moving)
    assert moving[0].message == "no reference yet: the robot has not held still for 0.3 s"
    still = run(d, noisy(rng, [0, 0, -29.4], 20), np.ones(20), t0=1.0)
    assert still[-1].status == "clear"
    assert np.max(np.abs(d.reference - [0, 0, -29.4])) < REF_TOL


def test_a_payload_mismatch_in_the_reference_never_trips_it():
    d = ContactDetector()
    rng = np.random.default_rng(2)
    mismatch = [0.0, 0.0, -29.4]  # 3 kg more than the model: the same at every pose
    run(d, noisy(rng, mismatch, 30), np.ones(30))
    reports = run(d, noisy(rng, mismatch, 500), np.zeros(500), t0=1.0)
    assert all(r.status == "clear" for r in reports)
    assert reports[-1].message.startswith("no contact: end-effector force ")


def test_a_force_during_a_motion_trips_it_after_hold_time():
    d = ContactDetector()
    rng = np.random.default_rng(3)
    run(d, noisy(rng, [0, 0, 0], 30), np.ones(30))
    forces = noisy(rng, [0, 0, 0], 100)
    forces[50:] += [0.0, 0.0, -30.0]
    reports = run(d, forces, np.zeros(100), t0=1.0)
    assert all(r.status == "clear" for r in reports[:51])  # the onset sample counts 0.02 s
    contact = reports[51]
    assert contact.status == "contact" and abs(contact.magnitude - 30.0) < 5 * FORCE_NOISE
    assert contact.message == (
        f"contact: external force {contact.magnitude:.1f} N on the end effector (threshold 20.0 N)"
    )
    assert all(r.status == "contact" for r in reports[51:])
    np.testing.assert_allclose(contact.force, [0, 0, -30.0], atol=5 * FORCE_NOISE)


def test_a_horizontal_force_trips_it_and_its_end_clears_it():
    d = ContactDetector()
    rng = np.random.default_rng(4)
    run(d, noisy(rng, [0, 0, -10], 30), np.ones(30))
    forces = noisy(rng, [0, 0, -10], 60)
    forces[10:30] += [25.0, 0.0, 0.0]
    reports = run(d, forces, np.zeros(60), t0=1.0)
    assert [r.status for r in reports[9:13]] == ["clear", "clear", "contact", "contact"]
    assert all(r.status == "clear" for r in reports[30:])


def test_a_single_sample_over_the_threshold_is_no_contact():
    d = ContactDetector()
    rng = np.random.default_rng(5)
    run(d, noisy(rng, [0, 0, 0], 30), np.ones(30))
    forces = noisy(rng, [0, 0, 0], 10)
    forces[5] += [0.0, 40.0, 0.0]
    assert all(r.status == "clear" for r in run(d, forces, np.zeros(10), t0=1.0))


def test_the_reference_follows_the_last_still_time_and_holds_during_motion():
    d = ContactDetector()
    rng = np.random.default_rng(6)
    run(d, noisy(rng, [0, 0, -5], 30), np.ones(30))
    # a load put on a still robot: taken into the reference within still_time
    reports = run(d, noisy(rng, [0, 0, -40], 30), np.ones(30), t0=1.0)
    assert reports[-1].status == "clear"
    assert np.max(np.abs(d.reference - [0, 0, -40])) < REF_TOL
    before = d.reference.copy()
    run(d, noisy(rng, [0, 0, -40], 30), np.zeros(30), t0=2.0)
    assert np.array_equal(d.reference, before)
    # a still run shorter than still_time keeps the old reference
    run(d, noisy(rng, [0, 0, -60], 10), np.ones(10), t0=3.0)
    assert np.array_equal(d.reference, before)


def test_disabled_reports_no_contact_but_keeps_the_reference():
    d = ContactDetector()
    off = ContactSettings(False, 20.0, 0.03, 0.3)
    rng = np.random.default_rng(7)
    run(d, noisy(rng, [0, 0, 0], 30), np.ones(30), settings=off)
    reports = run(d, noisy(rng, [0, 0, -50], 10), np.zeros(10), t0=1.0, settings=off)
    assert all(r.status == "disabled" for r in reports)
    assert d.reference is not None
    assert run(d, noisy(rng, [0, 0, -50], 1), np.zeros(1), t0=2.0)[0].status == "contact"


def test_the_end_effector_force_comes_back_from_the_residuals(config, random_valid_stack):
    """The node's input: external_wrenches of the residuals that an end-effector force makes."""
    plates = random_valid_stack(np.random.default_rng(8))
    E = np.zeros((4, 6))
    point = plates[4, :3, 3]
    E[3, 3:] = [12.0, -5.0, -30.0]
    E[3, :3] = np.cross(point, E[3, 3:])
    residual = leg_forces(config, plates, external=E) - leg_forces(config, plates)
    got = external_wrenches(config, plates, residual)
    np.testing.assert_allclose(got, E, atol=WRENCH_TOL)
