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
