"""The pose benchmark's bookkeeping: Table 2 definitions and a tiny end-to-end run."""

import gzip
import json
import os

import numpy as np

from assembler_ros.bench import poses
from assembler_ros.core import compiled
from assembler_ros.core.evaluation import evaluate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_small_run_writes_tables_and_plots(config, tmp_path):
    code = poses.main(
        config,
        n=3,
        seed=5,
        starts=2,
        workers=1,
        literal_n=1,
        out_dir=tmp_path,
        data_dir=None,
        command="test",
    )
    assert code == 0
    text = (tmp_path / "tables.md").read_text()
    for kind in ("Uniform", "Extreme", "Repeated"):
        assert f"| {kind} | GEN | 3 |" in text  # GEN stacks are valid by construction
    assert text.count("| OPT | 3 |") == 3  # OPT valid on every goal
    for name in ("fig7_max_force.png", "fig8_opt_time.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    rows = [json.loads(line) for line in gzip.open(tmp_path / "goals.jsonl.gz", "rt")]
    assert [(r["dataset"], r["index"]) for r in rows] == [
        (k, i) for k in poses.KINDS for i in range(3)
    ]
    for r in rows:  # the rows carry what the tables are computed from
        for solver in ("gen", "sik", "opt", "multi"):
            assert r[solver]["force_valid"] == (
                r[solver]["valid"] and r[solver]["max_force"] <= config.force_max
            )
            assert 0 < r[solver]["mean_abs_force"] <= r[solver]["max_force"]
    assert [sum(r["opt"]["valid"] for r in rows if r["dataset"] == k) for k in poses.KINDS] == [
        3,
        3,
        3,
    ]
    for r in rows:  # the suite runs both arms on the interpreter: the same optima
        twin = r["opt_interpreter"]
        assert twin["status"] == r["opt"]["status"] and twin["same_optimum"]
        assert abs(twin["max_force"] - r["opt"]["max_force"]) <= poses.SAME_OPTIMUM
        assert twin["solve_time"] > 0 and not twin["compiled_library"]
    assert text.count("| 3 of 3 | 0 of 3 |") == 3  # same optimum; compiled arm not on a library
    literal = [json.loads(line) for line in gzip.open(tmp_path / "literal.jsonl.gz", "rt")]
    assert [(r["dataset"], r["index"]) for r in literal] == [(k, 0) for k in poses.KINDS]
    rebuilt, figures = poses.report(tmp_path, tmp_path / "figures")
    assert rebuilt == text  # the tables follow from the raw rows alone
    assert [p.read_bytes()[:8] for p in figures] == [PNG_MAGIC] * 2


def test_table2_definitions(config):
    """OPT halving every force of a valid SIK pose is a 50 % reduction, by every reading of
    the average, and an improvement."""
    rest = config.rest_plates()
    sik = poses._report_row(evaluate(config, rest))
    # Same plates with half the gravity: every leg force exactly halves (forces are linear in g).
    opt = poses._report_row(evaluate(config.replace(gravity=config.gravity * 0.5), rest))
    row = poses.table2_row([{"sik": sik, "opt": {**opt, "solve_time": 0.01}}])
    for reduction in (row.mean_abs, row.sp_max, row.max):
        assert reduction is not None and abs(reduction.mean - 50.0) < 1e-9
    assert row.improved == 100.0 and row.opt_time.tolist() == [0.01]


def _timing_rows(kind, compiled_ms, interpreter_ms, same=None, force_valid=None):
    same = [True] * len(compiled_ms) if same is None else same
    force_valid = [True] * len(compiled_ms) if force_valid is None else force_valid
    return [
        {
            "dataset": kind,
            "opt": {"solve_time": c / 1e3, "force_valid": v},
            "opt_interpreter": {
                "solve_time": i / 1e3,
                "same_optimum": s,
                "compiled_library": True,
            },
        }
        for c, i, s, v in zip(compiled_ms, interpreter_ms, same, force_valid)
    ]


def _cells(lines, kind):
    (line,) = [x for x in lines if x.startswith(f"| {kind} |")]
    return [c.strip() for c in line.strip("|").split("|")]


def test_interpreter_section_needs_the_interpreter_arm_on_every_row():
    rows = _timing_rows("uniform", [5.0] * 4, [10.0] * 4)
    assert poses.interpreter_lines([]) == []
    assert (
        poses.interpreter_lines(
            [{k: v for k, v in r.items() if k != "opt_interpreter"} for r in rows]
        )
        == []
    )
    assert poses.interpreter_lines(rows[:1] + [{"dataset": "uniform", "opt": {}}]) == []
    assert any(x.startswith("| Uniform | 4 |") for x in poses.interpreter_lines(rows))


def test_interpreter_section_states_percentiles_ratio_targets_and_agreement():
    rng = np.random.default_rng(0)
    fast = rng.uniform(2.0, 9.0, 200)  # every compiled solve under both targets
    slow = 3 * fast
    slow_fast = rng.uniform(15.0, 30.0, 200)  # p50 and p95 over both
    rows = _timing_rows("uniform", fast, slow) + _timing_rows(
        "extreme", slow_fast, slow_fast, same=[k % 4 != 0 for k in range(200)]
    )
    lines = poses.interpreter_lines(rows)
    uniform, extreme = _cells(lines, "Uniform"), _cells(lines, "Extreme")
    assert uniform[1] == "200"
    assert uniform[2] == f"{np.median(fast):.1f} ms"
    assert uniform[3] == f"{np.percentile(fast, 95):.1f} ms"
    assert uniform[4] == f"{np.median(slow):.1f} ms"
    assert uniform[6] == "0.33"  # compiled / interpreter, of the p50s
    assert uniform[7:9] == ["met", "met"] and extreme[7:9] == ["MISSED", "MISSED"]
    assert extreme[6] == "1.00"
    assert uniform[9:11] == ["100.0 (99.7)", "yes"]
    assert uniform[11] == "200 of 200" and extreme[11] == "150 of 200"
    assert not any(x.startswith("| Repeated |") for x in lines)  # a dataset without rows


def test_interpreter_targets_are_inclusive():
    at = poses.interpreter_lines(_timing_rows("repeated", [10.0] * 19 + [20.0], [20.0] * 20))
    assert _cells(at, "Repeated")[7:9] == ["met", "met"]
    over = poses.interpreter_lines(_timing_rows("repeated", [10.5] * 20, [20.0] * 20))
    assert _cells(over, "Repeated")[7:9] == ["MISSED", "met"]


def test_interpreted_builds_on_the_interpreter_and_restores_the_setting(monkeypatch):
    for before in ("1", None):
        if before is None:
            monkeypatch.delenv(compiled.COMPILE_ENV, raising=False)
        else:
            monkeypatch.setenv(compiled.COMPILE_ENV, before)
        with poses._interpreted():
            assert not compiled.enabled()
        assert os.environ.get(compiled.COMPILE_ENV) == before


def test_interpreter_section_says_when_force_valid_drops_below_before():
    # Repeated before: 84.0 %; 83 of 100 force-valid is a drop, 84 of 100 is kept
    for k, kept in ((83, "NO"), (84, "yes")):
        rows = _timing_rows(
            "repeated", [5.0] * 100, [9.0] * 100, force_valid=[j < k for j in range(100)]
        )
        assert _cells(poses.interpreter_lines(rows), "Repeated")[9:11] == [f"{k:.1f} (84)", kept]
