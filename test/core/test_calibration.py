"""Load-cell calibration (assembler_ros.core.calibration): offsets and noise from readings at
a held pose, the collector's aborts, and the calibration file's round trip and refusals."""

import math

import numpy as np
import pytest
import yaml

from assembler_ros.core.calibration import (
    CalibrationError,
    OffsetCollector,
    calibration_document,
    estimate_offsets,
    load_calibration,
    no_calibration,
    save_calibration,
)
from assembler_ros.core.joints import joint_names
from assembler_ros.core.statics import leg_forces

NAMES = joint_names(4)
NOISE = 0.2  # N, the simulated load cells' noise
SAMPLES = 400  # readings per estimate
# N: an estimated offset is within 5 standard errors (NOISE / sqrt(SAMPLES)) of the truth
OFFSET_TOL = 5 * NOISE / math.sqrt(SAMPLES)
# relative: a sample std of SAMPLES normal readings is within 5 of its standard errors
# (1 / sqrt(2 (SAMPLES - 1))) of the truth
NOISE_REL_TOL = 5 / math.sqrt(2 * (SAMPLES - 1))
STILL_TOL = 5e-6  # m


def readings_at_rest(config, offsets, rng, k=SAMPLES):
    model = leg_forces(config, config.rest_plates()).ravel()
    return model, model + offsets + rng.normal(0.0, NOISE, (k, 24))


def test_offsets_and_noise_are_recovered_from_readings_at_a_held_pose(config):
    rng = np.random.default_rng(1)
    offsets = rng.uniform(-20.0, 20.0, 24)
    model, readings = readings_at_rest(config, offsets, rng)
    cal = estimate_offsets(readings, model, 5.0, 1234.5)
    assert cal.status == "ok" and cal.samples == SAMPLES and cal.stamp == 1234.5
    assert np.max(np.abs(cal.offsets - offsets)) < OFFSET_TOL
    assert np.max(np.abs(cal.noise_std / NOISE - 1.0)) < NOISE_REL_TOL
    assert "payload 5.00 kg" in cal.message


def test_estimate_refuses_too_few_or_non_finite_readings(config):
    model, readings = readings_at_rest(config, np.zeros(24), np.random.default_rng(2), k=3)
    with pytest.raises(CalibrationError, match="K >= 2"):
        estimate_offsets(readings[:1], model, 5.0, 0.0)
    readings[1, 7] = np.nan
    with pytest.raises(CalibrationError, match="reading 1 of leg 7"):
        estimate_offsets(readings, model, 5.0, 0.0)


def test_collector_returns_the_estimate_after_its_samples(config):
    rng = np.random.default_rng(3)
    offsets = rng.uniform(-20.0, 20.0, 24)
    model, readings = readings_at_rest(config, offsets, rng)
    lengths = np.full(24, 0.5)
    collector = OffsetCollector(SAMPLES, STILL_TOL, 5.0, NAMES)
    results = [collector.add(float(k), lengths, r, model) for k, r in enumerate(readings)]
    assert all(r is None for r in results[:-1]) and collector.collected == SAMPLES
    cal = results[-1]
    assert cal.status == "ok" and cal.stamp == SAMPLES - 1.0 and cal.payload_mass == 5.0
    np.testing.assert_allclose(cal.offsets, estimate_offsets(readings, model, 5.0, 0).offsets)


def test_collector_aborts_when_the_robot_moves_or_a_reading_is_missing(config):
    model, readings = readings_at_rest(config, np.zeros(24), np.random.default_rng(4), k=10)
    lengths = np.full(24, 0.5)
    collector = OffsetCollector(10, STILL_TOL, 5.0, NAMES)
    for k in range(3):
        # the wire's 1 um steps within still_tol are no motion
        assert collector.add(k, lengths + 1e-6 * k, readings[k], model) is None
    moved = lengths.copy()
    moved[9] += 12e-6
    cal = collector.add(3, moved, readings[3], model)
    assert cal.status == "aborted" and not np.any(cal.offsets)
    assert cal.message == (
        "calibration aborted after 3 of 10 readings: the robot moved: sp1_leg3 changed by "
        "12.0 um (still_tol 5.0 um)"
    )
    collector = OffsetCollector(10, STILL_TOL, 5.0, NAMES)
    assert collector.add(0, lengths, readings[0], model) is None
    bad = readings[1].copy()
    bad[20] = np.nan
    cal = collector.add(1, lengths, bad, model)
    assert (
        cal.status == "aborted" and "load cells ['sp3_leg2'] read no finite force" in cal.message
    )


def test_collector_refuses_too_few_samples():
    with pytest.raises(CalibrationError, match="samples must be an integer >= 2"):
        OffsetCollector(1, STILL_TOL, 5.0, NAMES)


def test_no_calibration_is_zero_offsets_and_unknown_noise():
    cal = no_calibration(24)
    assert cal.status == "none" and not np.any(cal.offsets) and np.all(np.isnan(cal.noise_std))


def test_the_file_round_trips_exactly(config, tmp_path):
    rng = np.random.default_rng(5)
    model, readings = readings_at_rest(config, rng.uniform(-20, 20, 24), rng)
    cal = estimate_offsets(readings, model, 5.0, 1712345678.25)
    path = tmp_path / "load_cells.yaml"
    save_calibration(path, cal, NAMES)
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == [
        "load_cell_offsets_N",
        "noise_std_N",
        "samples",
        "payload_mass_kg",
        "stamp",
    ]
    assert list(doc["load_cell_offsets_N"]) == NAMES
    back = load_calibration(path, NAMES)
    assert back.status == "ok" and back.samples == SAMPLES
    assert np.array_equal(back.offsets, cal.offsets)
    assert np.array_equal(back.noise_std, cal.noise_std)
    assert (back.payload_mass, back.stamp) == (5.0, 1712345678.25)
    assert not list(tmp_path.glob(".*.tmp"))  # written whole, nothing left over


def _document(config):
    rng = np.random.default_rng(6)
    model, readings = readings_at_rest(config, np.zeros(24), rng, k=5)
    return calibration_document(estimate_offsets(readings, model, 5.0, 10.0), NAMES)


def _drop_leg(doc):
    del doc["load_cell_offsets_N"]["sp2_leg4"]


def _unknown_leg(doc):
    doc["noise_std_N"]["sp4_leg0"] = 0.2


def _nan_offset(doc):
    doc["load_cell_offsets_N"]["sp0_leg1"] = math.nan


def _negative_noise(doc):
    doc["noise_std_N"]["sp3_leg5"] = -0.1


def _text_offset(doc):
    doc["load_cell_offsets_N"]["sp1_leg0"] = "1.0"


def _missing_key(doc):
    del doc["samples"]


def _unknown_key(doc):
    doc["offsets"] = {}


def _one_sample(doc):
    doc["samples"] = 1


def _negative_payload(doc):
    doc["payload_mass_kg"] = -1.0


@pytest.mark.parametrize(
    "mutate, problem",
    [
        (_drop_leg, "load_cell_offsets_N: missing legs ['sp2_leg4']"),
        (_unknown_leg, "noise_std_N: unknown legs ['sp4_leg0']"),
        (_nan_offset, "load_cell_offsets_N: sp0_leg1 must be a finite number (N), got nan"),
        (_negative_noise, "noise_std_N: sp3_leg5 must be a finite number >= 0 (N), got -0.1"),
        (_text_offset, "load_cell_offsets_N: sp1_leg0 must be a finite number (N), got '1.0'"),
        (_missing_key, "missing keys ['samples']"),
        (_unknown_key, "unknown keys ['offsets']"),
        (_one_sample, "samples: expected an integer >= 2, got 1"),
        (_negative_payload, "payload_mass_kg: expected a finite number >= 0, got -1.0"),
    ],
    ids=lambda v: v.__name__[1:] if callable(v) else None,
)
def test_a_malformed_file_is_refused_naming_the_file_and_the_problem(
    config, tmp_path, mutate, problem
):
    doc = _document(config)
    mutate(doc)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationError) as e:
        load_calibration(path, NAMES)
    assert str(e.value) == f"{path}: {problem}"


def test_a_file_that_is_not_yaml_or_not_a_mapping_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("load_cell_offsets_N: [1, 2\n")
    with pytest.raises(CalibrationError, match=rf"^{path}: not YAML \(") as e:
        load_calibration(path, NAMES)
    assert "\n" not in str(e.value)
    path.write_text("- 1\n- 2\n")
    with pytest.raises(CalibrationError, match="expected a mapping with keys"):
        load_calibration(path, NAMES)


def test_a_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_calibration(tmp_path / "none.yaml", NAMES)
