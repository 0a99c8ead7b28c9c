"""Simulated load cells: core statics at the FK of the lengths (assembler_ros.sim.load_cells)."""

import numpy as np
import pytest

from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.statics import leg_forces
from assembler_ros.sim.load_cells import LoadCellError, LoadCells
from assembler_ros.sim.simulator import rest_lengths

FULL_SCALE = 1048.575


def cells(config, noise=0.0, offsets=None, seed=0):
    return LoadCells(
        config,
        noise,
        np.zeros(24) if offsets is None else offsets,
        np.random.default_rng(seed),
        FULL_SCALE,
    )


def test_rest_stack_forces_match_the_notes_reference(config):
    forces = cells(config).true_forces(rest_lengths(config)).reshape(4, 6)
    np.testing.assert_allclose(
        forces.max(axis=1), [104.2232, 76.7432, 49.2633, 21.7833], atol=2e-3
    )


def test_forces_are_the_statics_of_the_stack_whose_lengths_were_measured(
    config, random_valid_stack
):
    rng = np.random.default_rng(3)
    lc = cells(config)
    for _ in range(3):
        plates = random_valid_stack(rng)
        lengths = chain_leg_lengths(config, plates).reshape(24)
        np.testing.assert_allclose(
            lc.true_forces(lengths), leg_forces(config, plates).reshape(24), atol=1e-6
        )


def test_noise_offsets_spikes_and_saturation(config):
    offsets = np.linspace(-2.0, 2.0, 24)
    lc = cells(config, noise=0.5, offsets=offsets, seed=1)
    lengths = rest_lengths(config)
    true = lc.true_forces(lengths)
    readings = np.array([lc.read(lengths) for _ in range(400)])
    np.testing.assert_allclose(readings.mean(axis=0), true + offsets, atol=5 * 0.5 / np.sqrt(400))
    assert readings.std(axis=0).mean() == pytest.approx(0.5, rel=0.1)
    lc.spikes[7] = 5000.0
    assert lc.read(lengths)[7] == FULL_SCALE  # the amplifier saturates at full scale


def test_lengths_without_forward_kinematics_raise(config):
    lengths = rest_lengths(config)
    lengths[:6] = [0.2, 0.9, 0.2, 0.9, 0.2, 0.9]
    with pytest.raises(LoadCellError, match="SP 0: no forward kinematics"):
        cells(config).true_forces(lengths)


def test_bad_settings_are_refused(config):
    with pytest.raises(ValueError, match="24 finite"):
        cells(config, offsets=np.zeros(3))
    with pytest.raises(ValueError, match="noise_std"):
        cells(config, noise=-1.0)
    with pytest.raises(ValueError, match="carries 4 SPs"):
        cells(config.replace(num_sps=2, plate_masses=np.ones(3)))
