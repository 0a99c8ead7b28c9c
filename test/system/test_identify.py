"""`assembler identify`: a recording's holds to a payload estimate, the identification goals,
and one-line errors for bad input."""

import json

import numpy as np
import pytest
import yaml

from assembler_ros.bench.payload_id import simulate_recording
from assembler_ros.cli import main, read_goals
from assembler_ros.core.joints import joint_names
from assembler_ros.core.payload_id import DEFAULT_TILT, identification_goals
from assembler_ros.core.transforms import taa_to_transform

MASS, COM = 2.5, [0.03, -0.02, 0.12]  # kg, m: the recorded payload
Z_MAX = 5.0  # sigma: the estimate's distance from the truth
NOISE = 0.2  # N per reading


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def recording(config, random_valid_stack, tmp_path):
    """(path, offsets): 3 held stacks, the names in reverse order, offsets in the readings."""
    rng = np.random.default_rng(1)
    stacks = [random_valid_stack(rng) for _ in range(3)]
    truth = config.replace(payload_mass=MASS, payload_point=COM)
    offsets = rng.normal(0.0, 3.0, 6 * config.num_sps)
    t, L, F = simulate_recording(truth, stacks, 2.0, NOISE, offsets, rng)
    names = joint_names(config.num_sps)[::-1]
    path = tmp_path / "recording.jsonl"
    path.write_text(
        "".join(
            json.dumps(
                {
                    "t": s,
                    "name": names,
                    "position": lengths[::-1].tolist(),
                    "effort": f[::-1].tolist(),
                }
            )
            + "\n"
            for s, lengths, f in zip(t, L, F)
        )
    )
    return path, offsets


def calibration_file(tmp_path, config, offsets):
    """A calibration file (core.calibration's format) holding ``offsets``."""
    names = joint_names(config.num_sps)
    path = tmp_path / "calibration.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "load_cell_offsets_N": dict(zip(names, map(float, offsets))),
                "noise_std_N": dict.fromkeys(names, NOISE),
                "samples": 100,
                "payload_mass_kg": 0.0,
                "stamp": 1.0,
            }
        )
    )
    return path


def test_identify_a_recording_with_its_calibration(capsys, config, recording, tmp_path):
    path, offsets = recording
    out_file = tmp_path / "estimate.json"
    code, _, err = run(
        capsys,
        "identify",
        path,
        "--calibration",
        calibration_file(tmp_path, config, offsets),
        "-o",
        out_file,
    )
    assert code == 0, err
    doc = json.loads(out_file.read_text())
    assert doc["status"] == "ok" and doc["poses"] == 3 and len(doc["holds"]) == 3
    assert abs(doc["mass_kg"] - MASS) < Z_MAX * doc["mass_std_kg"]
    for c, s, truth in zip(doc["com_m"], doc["com_std_m"], COM):
        assert abs(c - truth) < Z_MAX * s
    assert doc["identified"] == [True] * 3 and doc["unobservable"] == []
    assert all(h["t_end"] - h["t_start"] > 1.0 for h in doc["holds"])
    assert err.startswith("identify: 3 holds in ") and "mass 2.5" in err


def test_without_the_offsets_the_mass_is_off(capsys, recording):
    path, _ = recording
    code, out, _ = run(capsys, "identify", path)
    doc = json.loads(out)
    assert code in (0, 1) and not (doc["status"] == "ok" and abs(doc["mass_kg"] - MASS) < 0.01)


def test_a_recording_without_holds_is_refused_with_status_1(capsys, config, tmp_path):
    path = tmp_path / "moving.jsonl"
    rest = 0.48
    path.write_text(
        "".join(
            json.dumps({"t": 0.02 * k, "position": [rest + 0.001 * k] * 24, "effort": [1.0] * 24})
            + "\n"
            for k in range(50)
        )
    )
    code, out, err = run(capsys, "identify", path)
    assert code == 1
    assert json.loads(out)["status"] == "refused" and "no held poses" in err


def test_goals_at_gives_the_three_identification_goals(capsys, tmp_path):
    goal = [0.1, 0.0, 1.9, 0.0, 0.2, 0.0]
    out_file = tmp_path / "goals.jsonl"
    code, _, _ = run(capsys, "identify", "--goals-at", *goal, "--tilt", 0.3, "-o", out_file)
    assert code == 0
    goals = read_goals(str(out_file))  # `assembler pose --goals` reads them
    np.testing.assert_allclose(goals, identification_goals(taa_to_transform(goal), 0.3))
    code, out, _ = run(capsys, "identify", "--goals-at", *goal)
    expected = identification_goals(taa_to_transform(goal), DEFAULT_TILT)
    np.testing.assert_allclose([json.loads(x)["goal"] for x in out.splitlines()], expected)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["identify"], "give a recording FILE"),
        (["identify", "REC", "--goals-at", 0, 0, 2, 0, 0, 0], "not both"),
        (["identify", "--goals-at", 0, 0, 2, 0, 0, 0, "--tilt", 2], "--tilt: tilt must be in"),
        (["identify", "--goals-at", 0, 0, "nan", 0, 0, 0], "--goals-at"),
        (["identify", "MISSING"], "cannot read"),
        (["identify", "BAD_LINE"], "line 2: t 0.5 s is not after"),
        (["identify", "REC", "--calibration", "MISSING"], "--calibration"),
        (["identify", "REC", "--calibration", "BAD_CAL"], "--calibration"),
        (["identify", "REC", "--settle", -1], "settle must be finite and >= 0"),
        (["identify", "REC", "--prior", 0, "nan", 0], "prior point"),
    ],
)
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, recording, argv, message):
    rec, _ = recording
    bad_line = tmp_path / "bad.jsonl"
    row = {"position": [0.48] * 24, "effort": [0.0] * 24}
    bad_line.write_text(
        json.dumps({"t": 1.0, **row}) + "\n" + json.dumps({"t": 0.5, **row}) + "\n"
    )
    bad_cal = tmp_path / "bad.yaml"
    bad_cal.write_text("load_cell_offsets_N: 3\n")
    files = {"REC": rec, "MISSING": tmp_path / "missing", "BAD_LINE": bad_line, "BAD_CAL": bad_cal}
    code, _, err = run(capsys, *[files.get(a, a) if isinstance(a, str) else a for a in argv])
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("assembler: error: ") and message in err, err
