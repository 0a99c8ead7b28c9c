"""The `assembler` command line: outputs, JSON Lines, and one-line errors for bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from assembler_ros.cli import main
from assembler_ros.core.config import default_config_path

REST_GOAL = ["0", "0", "2.0277404", "0", "0", "0"]  # 4 x the rest height 0.5069351 m
REST_MAX_FORCE = 104.2232  # N, NOTES.md reference for the 4-SP rest stack
FORCE_TOL = 1e-4  # N, the reference figures' precision
THREE_GOALS = (
    [0, 0, 2.0277404, 0, 0, 0],
    [0.2, 0.1, 1.9, 0.3, -0.2, 0.1],
    [0.1, 0.0, 1.8, 0.0, 0.4, 0.0],
)


THREE_GOALS_TEXT = [[str(v) for v in g] for g in THREE_GOALS]


def goals_file(tmp_path: Path) -> Path:
    """THREE_GOALS as a --goals file (JSON Lines, no trailing newline)."""
    path = tmp_path / "goals.jsonl"
    path.write_text("\n".join(json.dumps({"goal": g}) for g in THREE_GOALS))
    return path


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def lines(text):
    return [json.loads(line) for line in text.splitlines() if line.strip()]


@pytest.fixture
def rest_doc(capsys, tmp_path):
    code, out, _ = run(capsys, "init", "--goal", *REST_GOAL)
    assert code == 0
    path = tmp_path / "rest.json"
    path.write_text(out)
    return path


def test_check_rest_stack(capsys, rest_doc):
    code, out, _ = run(capsys, "check", str(rest_doc))
    assert code == 0
    (doc,) = lines(out)
    assert doc["valid"] is True and doc["force_valid"] is True and doc["violations"] == []
    assert abs(doc["max_force"] - REST_MAX_FORCE) < FORCE_TOL
    assert set(doc) == {
        "plates",
        "leg_lengths",
        "leg_forces",
        "max_force",
        "valid",
        "force_valid",
        "violations",
    }
    assert len(doc["plates"]) == 5 and len(doc["leg_lengths"]) == 4


def test_check_reads_only_plates(capsys, tmp_path, rest_doc):
    doc = json.loads(rest_doc.read_text())
    path = tmp_path / "plates_only.json"
    path.write_text(json.dumps({"plates": doc["plates"]}, indent=2))  # a pretty-printed document
    code, out, _ = run(capsys, "check", str(path))
    assert code == 0 and abs(lines(out)[0]["max_force"] - REST_MAX_FORCE) < FORCE_TOL


def test_payload_option_changes_forces(capsys, rest_doc):
    _, out5, _ = run(capsys, "check", str(rest_doc))
    _, out0, _ = run(capsys, "check", "--payload", "0", str(rest_doc))
    _, out0b, _ = run(capsys, "--payload", "0", "check", str(rest_doc))
    assert lines(out0)[0]["max_force"] == lines(out0b)[0]["max_force"]
    # The bottom SP's legs carry the 5 kg payload: about 49 N over 6 inclined legs.
    assert lines(out5)[0]["max_force"] - lines(out0)[0]["max_force"] > 8.0


@pytest.mark.parametrize("method", ["same", "sik"])
def test_init_goals_file_writes_json_lines(capsys, tmp_path, method):
    goals = goals_file(tmp_path)
    code, out, _ = run(capsys, "init", "--goals", str(goals), "--method", method)
    docs = lines(out)
    assert code == 0 and len(docs) == 3
    assert docs[0]["valid"] and abs(docs[0]["max_force"] - REST_MAX_FORCE) < FORCE_TOL
    # Whatever an initialiser produced, `check` of its plates says the same thing
    # about forces (check has no goal, so it can only be more lenient on validity).
    for d in docs:
        path = tmp_path / "one.json"
        path.write_text(json.dumps(d))
        _, again, _ = run(capsys, "check", str(path))
        # TAA round trip through the document: forces agree to float precision.
        np.testing.assert_allclose(
            lines(again)[0]["leg_forces"], d["leg_forces"], rtol=1e-9, atol=1e-9
        )


def test_dataset_then_check(capsys, tmp_path):
    path = tmp_path / "uniform.jsonl"
    code, _, err = run(
        capsys, "dataset", "--kind", "uniform", "-n", "5", "--seed", "3", "-o", str(path)
    )
    assert code == 0
    records = lines(path.read_text())
    assert [r["index"] for r in records] == list(range(5))
    assert all(
        r["kind"] == "uniform" and len(r["goal"]) == 6 and r["gen"]["valid"] for r in records
    )
    assert "uniform: 5 stacks" in err and "rejected" in err
    code, out, _ = run(capsys, "check", str(path))  # a dataset file checks against its goals
    assert code == 0 and all(d["valid"] for d in lines(out))


def test_demo_shows_both_initialisers(capsys):
    code, out, _ = run(capsys, "demo")
    assert code == 0
    assert "same-SP initialiser" in out and "SIK initialiser" in out
    assert "max |force|: 104.22 N" in out  # the rest stack


def _bad_config(tmp_path):
    doc = yaml.safe_load(default_config_path().read_text())
    doc["/**"]["ros__parameters"]["assembler"]["leg"]["colour"] = "red"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


BAD_INPUTS = {
    "nan goal": (["init", "--goal", "0", "0", "nan", "0", "0", "0"], "NaN or infinite"),
    "infinite goal": (["init", "--goal", "0", "0", "inf", "0", "0", "0"], "NaN or infinite"),
    "negative payload": (["--payload", "-1", "demo"], "payload.mass"),
    "missing file": (["check", "/nonexistent/pose.json"], "cannot read"),
    "rom zero points": (["rom", "--points", "0"], "--points"),
    "rom negative payload": (["rom", "--payloads", "5", "-1"], "--payloads"),
    "rom nan centre": (["rom", "--centre", "nan", "0", "0"], "--centre"),
    "lock unknown leg": (["pose", "--goal", *REST_GOAL, "--lock", "sp9_leg0"], "sp9_leg0"),
    "lock not a number": (
        ["pose", "--goal", *REST_GOAL, "--lock", "sp1_leg3=abc"],
        "must be a number",
    ),
    "lock twice": (
        ["pose", "--goal", *REST_GOAL, "--lock", "sp1_leg3", "--lock", "sp1_leg3=0.45"],
        "more than once",
    ),
    "lock outside the stroke": (
        ["pose", "--goal", *REST_GOAL, "--lock", "sp1_leg3=2.0"],
        "outside the stroke",
    ),
    "lock literal": (
        ["pose", "--goal", *REST_GOAL, "--formulation", "literal", "--lock", "sp1_leg3"],
        "--formulation reduced",
    ),
    "rom lock outside the stroke": (["rom", "--lock", "sp0_leg0=0.1"], "outside the stroke"),
    "trajectory lock unknown leg": (
        ["trajectory", "--start", *REST_GOAL, "--goal", *REST_GOAL, "--lock", "leg3"],
        "leg3",
    ),
}


@pytest.mark.parametrize("name", sorted(BAD_INPUTS))
@pytest.mark.usefixtures("no_stray_output")
def test_bad_input_is_one_line_exit_2(capsys, name):
    argv, needle = BAD_INPUTS[name]
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert err.startswith("assembler: error:") and needle in err and len(err.splitlines()) == 1


def test_bad_files_are_one_line_exit_2(capsys, tmp_path, rest_doc):
    doc = json.loads(rest_doc.read_text())
    cases = {
        "wrong plates": (json.dumps({"plates": doc["plates"][:3]}), "expected 5 plates"),
        "not json": ("{this is not json", "not JSON"),
        "nan in plates": (json.dumps(doc).replace("2.0277404", "NaN", 1), "NaN or infinite"),
        "no plates": (json.dumps({"goal": [0] * 6}), "'plates'"),
    }
    for name, (text, needle) in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(text)
        code, out, err = run(capsys, "check", str(path))
        assert code == 2 and needle in err and len(err.splitlines()) == 1, (name, err)
    code, _, err = run(capsys, "--config", str(_bad_config(tmp_path)), "demo")
    assert code == 2 and "assembler.leg.colour: unknown key" in err


def test_console_script_reports_without_traceback(tmp_path):
    exe = Path(sys.executable).parent / "assembler"
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2")
    out = subprocess.run(
        [str(exe), "check", str(bad)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and out.stderr.startswith("assembler: error:")


def test_many_goals_stream_rows_with_their_index(capsys, tmp_path):
    goals = goals_file(tmp_path)
    for argv in (["pose", "--workers", "1"], ["init", "--method", "sik"]):
        code, out, _ = run(capsys, *argv, "--goals", str(goals))
        rows = lines(out)
        assert code == 0 and sorted(r["index"] for r in rows) == [0, 1, 2]
        assert all(
            r["goal"] == json.loads(goals.read_text().splitlines()[r["index"]])["goal"]
            for r in rows
        )
    code, out, err = run(capsys, "init", "--goals", str(goals), "--resume")  # nothing to complete
    assert (
        code == 2 and out == "" and "--resume: needs -o FILE" in err and len(err.splitlines()) == 1
    )


LOCK_TOL = 1e-6  # m


def test_pose_with_a_lock_holds_the_leg_at_its_rest_length(capsys):
    code, out, _ = run(capsys, "pose", "--goal", *THREE_GOALS_TEXT[1], "--lock", "sp1_leg3")
    assert code == 0
    (doc,) = lines(out)
    assert doc["status"] == "optimal"
    rest = json.loads(run(capsys, "init", "--goal", *REST_GOAL)[1])
    k = 6 * 1 + 3
    held = np.ravel(rest["leg_lengths"])[k]
    assert abs(np.ravel(doc["pose"]["leg_lengths"])[k] - held) <= LOCK_TOL


def test_trajectory_with_a_lock_keeps_the_leg_at_every_waypoint(capsys):
    code, out, err = run(
        capsys,
        "trajectory",
        "--start",
        *THREE_GOALS_TEXT[1],
        "--goal",
        *THREE_GOALS_TEXT[2],
        "--method",
        "naive",
        "--lock",
        "sp2_leg0=0.47",
    )
    assert code == 0, err
    assert "locked legs: sp2_leg0=0.4700 m" in err
    doc = json.loads(out)
    assert doc["status"] == "ok"
    legs = np.array([w["leg_lengths"] for w in doc["waypoints"]]).reshape(
        len(doc["waypoints"]), -1
    )
    assert np.abs(legs[:, 12] - 0.47).max() <= LOCK_TOL


SWEEP = (["0.45", "0", "1.75", "0", "0.45", "0"], ["-0.45", "0", "1.75", "0", "-0.45", "0"])


def test_trajectory_through_a_scene_obstacle_is_a_collision(capsys, tmp_path):
    scene = tmp_path / "scene.yaml"
    # a ball the end-effector plate passes through halfway (test/core/test_planner.py's sweep)
    scene.write_text(
        "obstacles:\n  - {name: ball, sphere: [0.03], position: [-0.1, 0.17, 1.96]}\n"
    )
    argv = ["trajectory", "--start", *SWEEP[0], "--goal", *SWEEP[1], "--method", "naive"]
    code, out, err = run(capsys, *argv, "--scene", str(scene))
    assert code == 1 and json.loads(out)["status"] == "collision"
    assert "plate4 and obstacle ball" in err
    code, out, err = run(capsys, *argv)  # without the scene the same sweep is a path
    assert code == 0 and json.loads(out)["status"] == "ok"
    scene.write_text("obstacles:\n  - {name: ball, sphere: [-1.0], position: [0, 0, 0]}\n")
    code, _, err = run(capsys, *argv, "--scene", str(scene))
    assert code == 2 and "--scene" in err and "ball" in err
    with pytest.raises(SystemExit) as exit_:  # argparse's own usage error
        run(capsys, *argv, "--clearance-min", "nan")
    assert exit_.value.code == 2 and "--clearance-min" in capsys.readouterr().err
