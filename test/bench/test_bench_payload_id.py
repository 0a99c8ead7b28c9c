"""The payload-identification bench (assembler_ros.bench.payload_id): its recordings, its
table, a tiny run that rebuilds."""

import dataclasses
import math

import numpy as np
import pytest

from assembler_ros import batch
from assembler_ros.bench import payload_id, raw, report
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.payload_id import held_poses
from assembler_ros.core.statics import leg_forces

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
WIRE_TOL = 1e-12  # relative: a value on the wire is an integer number of steps, to rounding
NOISE = 0.2  # N
MEAN_TOL = 5 * NOISE / math.sqrt(50)  # N, a hold's mean against the truth (>= 50 readings)


def test_a_simulated_recording_holds_each_stack_on_the_wire(config, random_valid_stack):
    rng = np.random.default_rng(1)
    stacks = [random_valid_stack(rng) for _ in range(3)]
    truth = config.replace(payload_mass=3.0, payload_point=[0.05, 0.0, 0.1])
    offsets = np.full(6 * config.num_sps, 0.7)
    t, L, F = payload_id.simulate_recording(truth, stacks, 2.0, NOISE, offsets, rng)
    np.testing.assert_allclose(np.diff(t), 1 / payload_id.RATE)
    for values, step in ((L, payload_id.LENGTH_WIRE), (F, payload_id.FORCE_WIRE)):
        np.testing.assert_allclose(
            values / step,
            np.round(values / step),
            rtol=0,
            atol=WIRE_TOL * np.abs(values / step).max(),
        )
    # no leg faster than velocity_max between readings (the moves)
    assert (
        np.abs(np.diff(L, axis=0)).max()
        <= truth.velocity_max / payload_id.RATE + payload_id.LENGTH_WIRE
    )
    holds = held_poses(config, t, L, F, offsets=offsets)
    assert len(holds) == 3
    for h, plates in zip(holds, stacks):
        np.testing.assert_allclose(
            chain_leg_lengths(config, h.T_base_plate),
            chain_leg_lengths(config, plates),
            atol=payload_id.LENGTH_WIRE,
        )
        np.testing.assert_allclose(h.forces, leg_forces(truth, plates), atol=MEAN_TOL)


def test_the_true_robot_changes_only_what_its_scenario_says(config):
    rng = np.random.default_rng(2)
    truth, mass, com = payload_id.true_robot(config, payload_id.SCENARIOS["baseline"], rng)
    assert payload_id.MASS_RANGE[0] <= mass <= payload_id.MASS_RANGE[1]
    assert all(lo <= c <= hi for c, (lo, hi) in zip(com, payload_id.COM_BOX))
    np.testing.assert_array_equal(truth.plate_masses, config.plate_masses)
    off, _, _ = payload_id.true_robot(config, payload_id.SCENARIOS["masses_1pct"], rng)
    assert np.all(off.plate_masses != config.plate_masses) and off.motor_mass != config.motor_mass
    none, mass, _ = payload_id.true_robot(config, payload_id.SCENARIOS["no_payload"], rng)
    assert mass == 0.0 and none.payload_mass == 0.0


def _row(
    scenario, err_mass, mass_std, err_com, com_std, identified=(True,) * 3, holds=3, mass=2.0
):
    com = np.array([0.0, 0.0, 0.1])
    return {
        "scenario": scenario,
        "index": 0,
        "reachable": True,
        "mass": mass,
        "com": com.tolist(),
        "holds": holds,
        "status": "ok",
        "est_mass": mass + err_mass,
        "mass_std": mass_std,
        "est_com": (com + err_com).tolist(),
        "com_std": [com_std if ok else None for ok in identified],
        "identified": list(identified),
        "unobservable": [] if all(identified) else [[0.0, 0.0, 1.0]],
        "residual_rms": 0.02,
        "time_ms": 5.0,
    }


def test_the_summary_counts_errors_coverage_and_unseen_directions():
    rows = [
        _row("baseline", 0.001, 0.001, np.array([0.001, 0.0, 0.0]), 0.001),
        _row("baseline", -0.003, 0.001, np.array([0.0, 0.003, 0.0]), 0.001, holds=2),
        # the unseen z error (from the prior) does not count in the com error
        _row("one_pose", 0.0, 0.001, np.array([0.0, 0.0, 0.05]), 0.001, (True, True, False)),
        {"scenario": "tilt_0.1", "index": 0, "reachable": False},
        # a mass within MASS_SIGMAS of 0: no com estimated, none counted
        _row("no_payload", 0.002, 0.001, np.zeros(3), 0.001, (False,) * 3, mass=0.0),
    ]
    scenarios = {k: dataclasses.asdict(v) for k, v in payload_id.SCENARIOS.items()}
    s = payload_id.summary(rows, scenarios)
    b = s["baseline"]
    assert (b["trials"], b["refused"], b["holds_wrong"], b["identified"]) == (2, 0, 1, 3.0)
    assert b["mass_max_g"] == pytest.approx(3.0) and b["mass_cover"] == 50.0
    assert b["com_cover"] == pytest.approx(100.0 * 5 / 6)  # one component 3 sigma off
    assert s["one_pose"]["com_p50_mm"] == pytest.approx(0.0, abs=1e-12)
    assert s["one_pose"]["identified"] == 2.0
    assert s["tilt_0.1"]["trials"] == 0 and s["tilt_0.1"]["goals"] == 1
    assert math.isnan(s["no_payload"]["com_p50_mm"]) and s["no_payload"]["trials"] == 1
    meta = {
        "command": "test",
        "machine": "m",
        "where": "here",
        "wall_time_s": 1.0,
        "n": 1,
        "seed": 1,
        "payload_kg": 5.0,
        "scenarios": scenarios,
    }
    text = payload_id.format_table(meta, rows)
    (line,) = [x for x in text.splitlines() if x.startswith("| baseline:")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[1:6] == ["2 of 2", "0", "1", "3.00", "2.00 / 2.90 / 3.00"]
    assert "| tilt_0.1: baseline, tilt 0.1 rad | 0 of 1 | 0 | 0 | - |" in text


def test_a_tiny_run_writes_rows_table_and_figure_that_rebuild(config, tmp_path):
    where = batch.parse_scheduler(None, 1)
    assert payload_id.main(config, tmp_path, "test", 1, 3, where) == 0
    rows = raw.read_rows(tmp_path / payload_id.ROWS)
    assert [r["scenario"] for r in rows] == list(payload_id.SCENARIOS)
    assert raw.read_meta(tmp_path)["scenarios"]["one_pose"]["poses"] == 1
    done = [r for r in rows if r["reachable"]]
    assert done and all(r["holds"] == payload_id.SCENARIOS[r["scenario"]].poses for r in done)
    assert (tmp_path / payload_id.FIGURE).read_bytes()[:8] == PNG_MAGIC
    table, text, figures = report.rebuild(tmp_path, tmp_path / "figures")
    assert table == tmp_path / payload_id.TABLE and text == table.read_text()
    assert [p.read_bytes()[:8] for p in figures] == [PNG_MAGIC]
