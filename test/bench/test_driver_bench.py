"""The driver timing benchmark runs and writes its table (assembler_ros.bench.driver); no timing
asserted."""

import pytest

from assembler_ros.bench import driver as bench

pytestmark = pytest.mark.usefixtures("leak_check")


def test_bench_prints_and_writes_the_figures(tmp_path, capsys):
    assert bench.main(["--seconds", "0.6", "--rates", "100", "200", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    text = (tmp_path / "results.md").read_text()
    assert (
        "Command: `python -m assembler_ros.bench.driver --seconds 0.6 --rates 100 200 --out"
        in text
    )
    for rate in ("| 100 |", "| 200 |"):
        assert rate in printed and rate in text
    assert "- 100 Hz with p99 jitter <= 1 ms:" in text and "- 200 Hz sustained:" in text
    row = next(line for line in text.splitlines() if line.startswith("| 200 |")).split("|")
    assert float(row[12]) == pytest.approx(66.6, abs=0.1)  # the planned worst case at 200 Hz
    assert 0 < float(row[10]) < 2 * 5040  # frames/s seen on the bus


def test_bad_arguments_exit_with_usage(capsys):
    with pytest.raises(SystemExit) as e:
        bench.main(["--seconds", "-1"])
    assert e.value.code == 2 and "--seconds: need a positive time" in capsys.readouterr().err
