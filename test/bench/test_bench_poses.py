"""The pose benchmark's bookkeeping: Table 2 definitions and a tiny end-to-end run."""

import gzip
import json

from assembler_ros.bench import poses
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
