"""Every committed table follows from its committed raw rows, byte for byte."""

import gzip
import json
import shutil
from pathlib import Path

import pytest

from assembler_ros.bench import raw, report

RESULTS = Path(__file__).resolve().parents[2] / "bench" / "results"
FOLDERS = report.results_folders(RESULTS)


def test_every_paper_bench_folder_has_raw_rows():
    benches = {raw.read_meta(f)["bench"] for f in FOLDERS}
    assert set(report.BENCHES) <= benches


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda f: f.name)
def test_the_committed_table_is_its_raw_rows_rebuilt(folder, tmp_path):
    table, text, figures = report.rebuild(folder, tmp_path)
    assert text == table.read_text(), f"{table} does not follow from its raw rows"
    assert figures and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in figures)


def test_check_fails_when_a_raw_row_changes(tmp_path, capsys):
    src = RESULTS / "poses"
    folder = tmp_path / "poses"
    shutil.copytree(src, folder)
    assert report.main([folder], check=True) == 0
    rows = raw.read_rows(folder / "goals.jsonl.gz")
    rows[0]["opt"]["force_valid"] = not rows[0]["opt"]["force_valid"]
    raw.write_rows(folder / "goals.jsonl.gz", rows)
    assert report.main([folder], check=True) == 1
    assert "DIFFERS" in capsys.readouterr().out


def test_rows_round_trip_and_equal_rows_give_equal_bytes(tmp_path):
    rows = [{"a": 0.1 + 0.2, "b": [1, None]}, {"a": 1e-300}]
    one, two = (
        raw.write_rows(tmp_path / "1.jsonl.gz", rows),
        raw.write_rows(tmp_path / "2.jsonl.gz", rows),
    )
    assert raw.read_rows(one) == rows  # floats survive JSON exactly
    assert one.read_bytes() == two.read_bytes()
    assert [json.loads(x) for x in gzip.open(one, "rt")] == rows


def test_share_verdict_uses_the_two_sample_interval():
    # 50 % of 1000 against 50 % of 10000: equal; +-3.25 points is the 95 % half-width there
    assert raw.share_verdict(500, 1000, 50.0, 10_000) == "yes"
    assert raw.share_verdict(532, 1000, 50.0, 10_000) == "yes"
    assert raw.share_verdict(534, 1000, 50.0, 10_000).startswith("no (+3.4 +- 3.2")
