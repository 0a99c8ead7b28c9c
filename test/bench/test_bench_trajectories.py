"""The trajectory benchmark end to end on a tiny dataset: tables, re-check, plots."""

from assembler_ros.bench import trajectories

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_small_run_writes_table_and_plots(config, tmp_path):
    code = trajectories.main(
        config, n=2, seed=3, workers=1, out_dir=tmp_path, data_dir=None, command="test"
    )
    assert code == 0
    text = (tmp_path / "table3.md").read_text()
    rows = [line for line in text.splitlines() if "| trust |" in line or "| naive |" in line]
    assert len(rows) == 6  # two methods x three datasets
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2] == "2"  # pairs
        assert cells[-1] == "0"  # no waypoint of an ok plan fails the independent re-check
    for name in ("fig10_max_force.png", "fig11_energy.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    text, figures = trajectories.report(tmp_path, tmp_path / "figures")
    assert text == (tmp_path / "table3.md").read_text()  # the table follows from its raw rows
    assert [p.read_bytes()[:8] for p in figures] == [PNG_MAGIC] * 2


def _trust_row(over, ends=400.0, force_valid=True, status="ok", reason="", time=0.3):
    metrics = {
        "max_force_mid": ends + over,
        "max_force_ends": ends,
        "behaved": over <= 0,
        "force_valid": force_valid,
    }
    return {
        "dataset": "uniform",
        "method": "trust",
        "status": status,
        "reason": reason,
        "time": time,
        "planned": {"behaved": True},
        "executed": metrics if status == "ok" else None,
    }


def test_bound_section_counts_pairs_against_the_targets():
    """4 pairs: two within 1 N, one 2 N over (not force-valid, both ends under f_max), one
    failed: 50 % within (missed), 2 of 3 force-valid where both ends are (missed), planned
    behaved in 3 of 4 (a failed plan is not behaved: missed)."""
    rows = [
        _trust_row(0.2),
        _trust_row(1.0, reason="no path within the endpoints' max force + 1 N (...)"),
        _trust_row(2.0, force_valid=False),
        _trust_row(0.0, status="no_convergence", time=0.9),
    ]
    meta = {"path_force_tol": 1.0, "force_max_n": 889.6}
    lines = trajectories._bound_section(meta, trajectories._grouped(rows))
    (row,) = [line for line in lines if line.startswith("| Uniform")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:8] == ["4", "50.0", "MISSED", "2 / 3", "MISSED", "75.0 (100.0)", "MISSED"]
    assert cells[8:10] == ["0.300 s", "met"]  # median of 0.3, 0.3, 0.3, 0.9
    assert cells[10:] == ["1.00", "1.80", "2.00", "1"]
