"""Load-cell faults, external forces and the carried payload of the simulator
(assembler_ros.sim.load_cells, sim.simulator).

On ``LoadCells`` directly (the readings' arithmetic) and on the in-process ``Simulator`` (the
frames a host receives); test_sim_process runs the same frame checks through ``SimProcess``.
"""

import re
import uuid

import numpy as np
import pytest
from test_simulator import answer, rig  # noqa: F401 - rig: the fixture

from assembler_ros.can import protocol as P
from assembler_ros.core.chain import compose
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.statics import leg_forces
from assembler_ros.sim.load_cells import LoadCells
from assembler_ros.sim.simulator import SimConfig, Simulator, rest_lengths

FULL_SCALE = 1048.575  # N, the wire's range
WIRE = 1e-3  # N, the wire's resolution: a reading is a whole number of mN
# N: the load cells' statics at the FK of exact lengths vs the core's at the stack itself
# (the FK converges to far below a micrometre)
STATICS_TOL = 1e-6
# N: the statics at the FK of the wire-rounded lengths vs those at the FK the test solves
# itself from the same lengths (both converge from the rest pose)
FK_TOL = 1e-6
NOISE = 0.5  # N, the noise of the tests that need readings to change
WHOLE_MN_TOL = 1e-9  # mN: a wire value divided by 1 mN is whole but for float rounding


def cells(config, noise=0.0, seed=0):
    return LoadCells(config, noise, np.zeros(24), np.random.default_rng(seed), FULL_SCALE)


def by_hand(T_base_plate, plate, force, point):
    """(N, 6) the external wrenches of ``force`` (3,) N at ``point`` (3,) m of ``plate``'s
    frame: [c x f; f] with c the point in the base frame."""
    E = np.zeros((len(T_base_plate) - 1, 6))
    c = T_base_plate[plate][:3, :3] @ np.asarray(point) + T_base_plate[plate][:3, 3]
    E[plate - 1] = np.concatenate([np.cross(c, force), force])
    return E


def statics_at_lengths(config, lengths, external=None):
    """(24,) N, the core's statics at the FK of ``lengths`` (24,) m."""
    results = chain_forward_kinematics(config.sps, np.asarray(lengths).reshape(4, 6))
    assert all(r.ok for r in results)
    plates = compose(np.array([r.T_bottom_top for r in results]))
    E = None if external is None else external(plates)
    return leg_forces(config, plates, E).reshape(24)


# -- LoadCells ------------------------------------------------------------------------


def test_an_external_force_reads_as_the_statics_with_its_wrench(config, random_valid_stack):
    rng = np.random.default_rng(7)
    lc = cells(config)
    for plate in (1, 2, 3, 4):
        plates = random_valid_stack(rng)
        lengths = chain_leg_lengths(config, plates).reshape(24)
        force, point = rng.normal(0.0, 30.0, 3), rng.uniform(-0.1, 0.1, 3)
        lc.apply_external_force(plate, force, point)
        np.testing.assert_allclose(
            lc.true_forces(lengths),
            leg_forces(config, plates, by_hand(plates, plate, force, point)).reshape(24),
            atol=STATICS_TOL,
        )
        lc.apply_external_force(plate, (0.0, 0.0, 0.0))  # removed: the plain statics again
        np.testing.assert_allclose(
            lc.true_forces(lengths), leg_forces(config, plates).reshape(24), atol=STATICS_TOL
        )


def test_the_force_is_recomputed_at_each_pose_and_when_it_changes(config, random_valid_stack):
    rng = np.random.default_rng(8)
    lc = cells(config)
    lengths = rest_lengths(config)
    before = lc.true_forces(lengths)
    lc.apply_external_force(4, (0.0, 20.0, 0.0), (0.05, 0.0, 0.0))
    pushed = lc.true_forces(lengths)  # same lengths: the cached statics are not reused
    assert np.max(np.abs(pushed - before)) > 1.0
    plates = random_valid_stack(rng)  # another pose: the point moves with the plate
    np.testing.assert_allclose(
        lc.true_forces(chain_leg_lengths(config, plates).reshape(24)),
        leg_forces(config, plates, by_hand(plates, 4, (0.0, 20.0, 0.0), (0.05, 0.0, 0.0))).reshape(
            24
        ),
        atol=STATICS_TOL,
    )


def test_a_downward_force_at_the_payload_point_weighs_as_that_much_more_payload(
    config, random_valid_stack
):
    # independent of leg_forces' external argument: the same load, once as a wrench, once
    # as payload mass
    extra = 3.0  # kg
    point = np.array([0.02, -0.01, 0.06])
    plates = random_valid_stack(np.random.default_rng(9))
    lengths = chain_leg_lengths(config, plates).reshape(24)
    carried = config.replace(payload_point=point)
    lc = cells(carried)
    lc.apply_external_force(4, extra * config.gravity, point)
    heavier = cells(carried.replace(payload_mass=config.payload_mass + extra))
    np.testing.assert_allclose(
        lc.true_forces(lengths), heavier.true_forces(lengths), atol=STATICS_TOL
    )


def test_readings_are_wire_values(config):
    lc = cells(config, noise=NOISE)
    reading = lc.read(rest_lengths(config))
    mN = reading / WIRE
    assert np.max(np.abs(mN - np.rint(mN))) < WHOLE_MN_TOL


def test_a_frozen_cell_repeats_its_last_reading_exactly(config, random_valid_stack):
    lc = cells(config, noise=NOISE)
    lengths = rest_lengths(config)
    last = lc.read(lengths)
    lc.freeze([3, 10])
    other = chain_leg_lengths(config, random_valid_stack(np.random.default_rng(1))).reshape(24)
    lc.spikes[3] = 50.0  # no change reaches a stuck sensor
    for at in (lengths, other, other):
        reading = lc.read(at, t=5.0)
        assert reading[3] == last[3] and reading[10] == last[10]
    assert reading[4] != last[4]  # the others are live
    lc.freeze([10], False)
    assert lc.read(lengths)[10] != last[10] and lc.read(lengths)[3] == last[3]


def test_a_cell_frozen_before_its_first_reading_freezes_at_it(config):
    lc = cells(config, noise=NOISE)
    lc.freeze([0])
    first = lc.read(rest_lengths(config))[0]
    assert lc.read(rest_lengths(config))[0] == first


def test_a_dead_cell_reads_zero(config):
    lc = cells(config, noise=NOISE)
    lc.spikes[5] = 100.0
    lc.kill([5, 6])
    reading = lc.read(rest_lengths(config))
    assert reading[5] == 0.0 and reading[6] == 0.0 and np.all(reading[:5] > 10.0)
    lc.freeze([6])  # frozen while dead: the last value sent was 0
    lc.kill([5, 6], False)
    reading = lc.read(rest_lengths(config))
    assert reading[5] == pytest.approx(lc.true_forces(rest_lengths(config))[5] + 100.0, abs=5)
    assert reading[6] == 0.0


def test_a_drift_grows_at_its_rate_from_when_it_was_set_and_saturates(config):
    lc = cells(config)
    lengths = rest_lengths(config)
    true = lc.true_forces(lengths)
    lc.drift([2], 1.5, t=10.0)
    lc.drift([7], -400.0, t=10.0)
    for t in (10.0, 12.0, 13.5):
        reading = lc.read(lengths, t)
        assert reading[2] == pytest.approx(true[2] + 1.5 * (t - 10.0), abs=WIRE)
    assert lc.read(lengths, 20.0)[7] == -FULL_SCALE  # through the same saturation
    lc.drift([2], 2.0, t=20.0)  # a new rate starts again from 0
    assert lc.read(lengths, 21.0)[2] == pytest.approx(true[2] + 2.0, abs=WIRE)
    lc.drift([2, 7], 0.0, t=30.0)  # 0 removes it
    np.testing.assert_allclose(lc.read(lengths, 99.0), true, atol=WIRE)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda lc: lc.apply_external_force(0, (0, 0, 1)), "plate must be 1..4, got 0"),
        (lambda lc: lc.apply_external_force(5, (0, 0, 1)), "plate must be 1..4, got 5"),
        (lambda lc: lc.apply_external_force(True, (0, 0, 1)), "plate must be 1..4, got True"),
        (
            lambda lc: lc.apply_external_force(4, (0, np.nan, 1)),
            "external force: expected 3 finite numbers",
        ),
        (lambda lc: lc.apply_external_force(4, (0, 1)), "external force: expected 3 finite"),
        (
            lambda lc: lc.apply_external_force(4, (0, 0, 1), (0, 0, np.inf)),
            "external force point: expected 3 finite numbers",
        ),
        (lambda lc: lc.drift([1], np.nan, 0.0), "drift rate: expected a finite number"),
    ],
)
def test_bad_load_cell_injections_are_refused(config, call, message):
    lc = cells(config)
    with pytest.raises(ValueError, match=re.escape(message)):
        call(lc)
    assert lc.applied_wrenches(np.tile(np.eye(4), (5, 1, 1))) is None  # nothing applied


# -- the carried payload ----------------------------------------------------------------


def test_the_simulator_weighs_the_payload_it_is_given(config):
    point = np.array([0.0, 0.03, 0.1])
    settings = SimConfig(force_noise_std=0.0, payload_mass=8.0, payload_point=point)
    carried = settings.carried(config)
    assert carried.payload_mass == 8.0 and np.array_equal(carried.payload_point, point)
    assert SimConfig().carried(config) is config  # unset: the description's
    assert SimConfig(payload_mass=2.0).carried(config).payload_point.tolist() == [0.0, 0.0, 0.0]
    sim = Simulator.open("virtual", f"pl-{uuid.uuid4().hex[:8]}", config, settings)
    try:
        lengths = np.round(rest_lengths(config), 6)
        np.testing.assert_allclose(
            sim.true_forces(), statics_at_lengths(carried, lengths), atol=FK_TOL
        )
        assert np.max(np.abs(sim.true_forces() - statics_at_lengths(config, lengths))) > 1.0
    finally:
        sim.close()


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(payload_mass=-1.0), "payload_mass must be finite and >= 0 kg (or None), got -1.0"),
        (dict(payload_mass=float("nan")), "payload_mass must be finite"),
        (dict(payload_mass=True), "payload_mass must be finite"),
        (dict(payload_point=(0.0, 0.1)), "payload_point: expected 3 finite numbers"),
        (dict(payload_point=(0.0, 0.1, np.nan)), "payload_point: expected 3 finite numbers"),
    ],
)
def test_a_bad_payload_is_refused(settings, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        SimConfig(**settings)


# -- the frames a host receives ------------------------------------------------------------


def received_forces(host, counter):
    """(24,) N, the LoadCell frames answering heartbeat ``counter`` (NaN for a missing one)."""
    forces = np.full(24, np.nan)
    for f in answer(host, counter):
        if isinstance(f, P.LoadCellFrame):
            forces[3 * f.group : 3 * f.group + 3] = f.forces
    return forces


def check_sensor_faults_and_a_push_reach_the_wire(devices, config):
    """``devices``: (simulator or its proxy, host bus), the simulator without noise."""
    sim, host = devices
    before = received_forces(host, 1)
    sim.freeze_load_cells([3])
    sim.kill_load_cells([5])
    sim.drift_load_cells([20], 200.0)
    since = sim.sim_time()
    force, point = np.array([10.0, 0.0, -30.0]), np.array([0.05, 0.0, 0.02])
    sim.apply_external_force(4, force, point)
    lengths = np.round(rest_lengths(config), 6)
    expected = statics_at_lengths(config, lengths, lambda plates: by_hand(plates, 4, force, point))
    np.testing.assert_allclose(sim.true_forces(), expected, atol=FK_TOL)
    early = sim.sim_time()
    forces = received_forces(host, 2)
    late = sim.sim_time()
    assert forces[3] == before[3]  # frozen: the last value sent, although the load changed
    assert forces[5] == 0.0  # dead, its frame still sent
    assert (early - since) * 200.0 - WIRE <= forces[20] - expected[20] <= (late - since) * 200.0
    live = [k for k in range(24) if k not in (3, 5, 20)]
    np.testing.assert_allclose(forces[live], expected[live], atol=WIRE)
    assert np.max(np.abs(forces[live] - before[live])) > 1.0  # the push reached the wire
    sim.freeze_load_cells([3], False)
    sim.kill_load_cells([5], False)
    sim.drift_load_cells([20], 0.0)
    sim.apply_external_force(4, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(received_forces(host, 3), before, atol=WIRE)


def check_bad_injections_are_refused(devices):
    sim, _ = devices
    for call, message in [
        (lambda: sim.freeze_load_cells([24]), "leg 24 is not a leg index 0..23"),
        (lambda: sim.kill_load_cells([-1]), "leg -1 is not a leg index 0..23"),
        (lambda: sim.drift_load_cells([True], 1.0), "leg True is not a leg index"),
        (lambda: sim.drift_load_cells([2], float("inf")), "drift rate: expected a finite"),
        (lambda: sim.spike_load_cell([1.0], 5.0), "leg 1.0 is not a leg index"),
        (lambda: sim.spike_load_cell([1], float("nan")), "spike force: expected a finite"),
        (lambda: sim.apply_external_force(7, (0, 0, 1)), "plate must be 1..4, got 7"),
        (lambda: sim.apply_external_force(4, (0, 0)), "external force: expected 3 finite"),
    ]:
        with pytest.raises(ValueError, match=re.escape(message)):
            call()


def test_sensor_faults_and_a_push_reach_the_wire(rig, config):  # noqa: F811
    check_sensor_faults_and_a_push_reach_the_wire(rig, config)


def test_bad_injections_are_refused(rig):  # noqa: F811
    check_bad_injections_are_refused(rig)
