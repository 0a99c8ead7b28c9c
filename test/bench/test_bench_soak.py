"""The soak benchmark (assembler_ros.bench.soak): its summary on synthetic rows, one short driver
run."""

import json

import pytest

from assembler_ros.bench import soak

pytestmark = pytest.mark.usefixtures("leak_check")


def _row(motion, status="SUCCEEDED", stops=(), error=0.0005, speed=0.02, margin=70.0, **extra):
    return {
        "motion": motion,
        **extra,
        "status": status,
        "stops": [{"cause": soak.cause(t), "text": t} for t in stops],
        "final_error_mm": error,
        "max_speed_mps": speed,
        "velocity_max_mps": 0.025,
        "stroke_margin_mm": margin,
    }


STALE = "feedback of sp0_leg0, sp0_leg1, sp0_leg2 is 31 ms old (limit 30 ms)"


def test_stop_causes_are_told_apart():
    assert soak.cause(STALE) == "staleness"
    assert soak.cause("no load-cell data received from sp1_leg0") == "staleness"
    assert soak.cause("actuator status of sp0_leg0 is 310 ms old (limit 300 ms)") == "staleness"
    assert (
        soak.cause(
            "path tolerance: sp2_leg2 is 5.10 mm from its setpoint (path_tolerance 5 mm): aborted"
        )
        == "path tolerance"
    )
    assert soak.cause("setpoint guard refused to send: setpoint of sp0_leg0 ...") == "guard"
    assert (
        soak.cause("load cell of sp0_leg2 reads 896.2 N, beyond the limit +-889.644 N: quick stop")
        == "other"
    )
    assert (
        soak.cause(
            "stopped: contact: external force 31.2 N on the end effector (threshold 20.0 N)"
        )
        == "contact"
    )


def test_totals_and_verdicts_of_synthetic_rows():
    rows = [
        _row(0),
        _row(1, "ABORTED", [STALE], error=None, margin=12.5),
        _row(2, stops=["path tolerance: sp2_leg2 is 5.10 mm"], error=0.02, speed=0.0251),
    ]
    t = soak.totals(rows)
    assert t["motions"] == 3 and t["succeeded"] == 2 and t["aborted"] == 1 and t["unmeasured"] == 1
    assert t["stops"] == {
        "staleness": 1,
        "path tolerance": 1,
        "guard": 0,
        "contact": 0,
        "other": 0,
    }
    assert (
        t["final_error_mm_max"] == 0.02
        and t["max_speed_mps"] == 0.0251
        and t["stroke_margin_mm_min"] == 12.5
    )
    lines = soak.verdicts(t)
    assert lines[0] == (
        "- no spurious stop in 3 motions: MISSED (2 stops: staleness 1, path tolerance 1, "
        "guard 0, contact 0, other 0; 1 aborted)"
    )
    assert (
        lines[1]
        == "- every final error below 0.01 mm: MISSED (max 0.0200 mm; 1 motions not measured)"
    )
    assert lines[2].startswith("- commanded speed within velocity_max: MISSED (max 0.02510 m/s")
    good = soak.verdicts(soak.totals([_row(0), _row(1)]))
    assert all(": met (" in line for line in good), good


def test_a_load_cell_flag_in_a_normal_motion_misses_the_monitored_target():
    flag = {"monitor": "state: load cells", "level": "WARN", "message": "sp1_leg3: offset"}
    flagged = soak.totals([_row(0), _row(1, flags=[flag])])
    assert flagged["flags"] == 1
    lines = soak.verdicts(flagged, monitored=True)
    assert lines[0].startswith("- no load-cell flag") and "MISSED (1 flags)" in lines[0]
    assert not any("load-cell flag" in line for line in soak.verdicts(flagged))  # driver only
    assert soak.verdicts(soak.totals([_row(0)]), monitored=True)[0].endswith("met (0 flags)")
    assert "WARN sp1_leg3: offset" in "\n".join(soak.motion_table([_row(1, flags=[flag])]))


def test_tables_show_each_motion_and_each_variant():
    rows = [
        _row(0, variant="inprocess", ages_ms={"n": 3, "p50": 6.0, "p99": 31.0, "max": 31.0}),
        _row(0, variant="process", ages_ms={"n": 3, "p50": 6.0, "p99": 9.0, "max": 9.0}),
    ]
    table = soak.motion_table(rows)
    assert (
        table[2]
        == "| 0 | inprocess | SUCCEEDED | 0 | 0 | 0.0005 | 0.02000 | 70.00 | 6.0 / 31.0 / 31.0 |"
    )
    ages = {
        "inprocess": soak.np.array([0.006, 0.007, 0.031]),
        "process": soak.np.array([0.006] * 3),
    }
    totals = soak.totals_table({"inprocess": rows[:1], "process": rows[1:]}, ages)
    assert len(totals) == 4 and totals[0].count("|") == totals[1].count("|") == totals[2].count(
        "|"
    )
    assert totals[2].endswith("| 7.00 / 30.52 / 31.00 (3) |")


def test_a_short_driver_run_writes_its_rows_and_summary(tmp_path):
    assert (
        soak.main(
            [
                "--driver-only",
                "-n",
                "1",
                "--rounds",
                "1",
                "--sim",
                "process",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    (row,) = [json.loads(line) for line in (tmp_path / "motions.jsonl").read_text().splitlines()]
    assert row["variant"] == "process" and row["status"] == "SUCCEEDED" and row["stops"] == []
    assert row["final_error_mm"] < 0.01 and row["max_speed_mps"] <= row["velocity_max_mps"]
    assert set(row["ages_ms"]) >= {"p50", "p99", "max"}  # reported, not asserted: a timing figure
    text = (tmp_path / "summary.md").read_text()
    assert (
        "Command: `assembler bench soak --driver-only -n 1 --rounds 1 --sim process --out" in text
    )
    assert "- every final error below 0.01 mm: met" in text


def test_bad_arguments_exit_with_usage(capsys):
    for argv, reason in (
        (["-n", "0"], "-n: need at least 1 motion"),
        (["--load", "thread"], "--load thread needs --driver-only"),
        (["--driver-only", "-n", "2", "--rounds", "3"], "--rounds: need 1 .. n = 2"),
    ):
        with pytest.raises(SystemExit) as e:
            soak.main(argv)
        assert e.value.code == 2 and reason in capsys.readouterr().err
