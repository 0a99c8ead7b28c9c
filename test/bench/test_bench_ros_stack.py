"""The ROS stack benchmark runs its node processes and writes its tables
(assembler_ros.bench.ros_stack); figures are checked for plausibility, no timing asserted."""

import os

import pytest

from assembler_ros.bench import ros_stack as bench

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.usefixtures("leak_check")]


def _rows(text: str, first_cell: str) -> list[list[str]]:
    """Cells of the table rows whose first cell is ``first_cell``."""
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == first_cell:
            rows.append(cells)
    return rows


def _ms(cell: str) -> float:
    return float(cell) / 1e3


def test_short_run_prints_and_writes_every_table(tmp_path, capsys):
    domain = os.environ.get("ROS_DOMAIN_ID")
    argv = ["--requests", "3", "--seconds", "1", "--rates", "100", "200", "--out", str(tmp_path)]
    assert bench.main(argv) == 0
    assert os.environ.get("ROS_DOMAIN_ID") == domain  # the run's domain does not outlive it
    printed = capsys.readouterr().out
    text = (tmp_path / "results.md").read_text()
    assert f"Command: `python -m assembler_ros.bench.ros_stack {' '.join(argv)}`" in text
    assert "cores" in text and "Load average (1 / 5 / 15 min)" in text and "RMW rmw_" in text
    assert "Each node in its own process" in text and "publish_rate_hz 50" in text
    assert "comparison" not in text  # the deployed nodes only, no executor comparison

    # 1. plan_pose: 3 served goals (reachable), the planner's solve time inside the round trip
    for label in (
        "round trip (client -> /planner/plan_pose -> client)",
        "planner solve time (its /diagnostics solve_time_s)",
        "round trip - solve time (DDS + node overhead)",
    ):
        (row,) = _rows(text, label)
        assert row[1] == "3" and _rows(printed, label) == [row]
        p50, p95, top = (_ms(c) for c in row[2:5])
        assert 0 < p50 <= p95 <= top < 30.0
    (rtt,) = _rows(text, "round trip (client -> /planner/plan_pose -> client)")
    (solve,) = _rows(text, "planner solve time (its /diagnostics solve_time_s)")
    assert _ms(solve[2]) < _ms(rtt[2])
    (refused,) = _rows(text, "round trip, refused before solving (frame_id map)")
    assert refused[1] == str(bench.REFUSED_REQUESTS) and 0 < _ms(refused[2]) < 30.0
    (first,) = _rows(text, "first request (builds the CasADi model; not in the rows above)")
    assert 0 < _ms(first[2]) < 120.0
    assert "Served 3, failed 0" in text

    # 2. state node, then the relay: one row per rate, plates came back with the JointState stamps
    rows = [r for r in _rows(text, "state") + _rows(text, "relay") if len(r) == 15]
    assert [r[:2] for r in rows] == [
        ["state", "100"],
        ["state", "200"],
        ["relay", "100"],
        ["relay", "200"],
    ]
    assert [r[:2] for r in _rows(printed, "relay")] == [["relay", "100"], ["relay", "200"]]
    for r in rows:
        rate, published, out, delivered = (float(c) for c in r[1:5])
        assert 0.9 * rate <= published <= 1.1 * rate
        assert 0 < out <= published + 1 and 0 < delivered <= 100.0
        p50, p99, top, rmw50, rmw99 = (_ms(c) for c in r[5:10])
        assert 0 < p50 <= p99 <= top < 5.0 and 0 < rmw50 <= rmw99 < 5.0
        assert rmw50 <= p50  # the middleware's receive time comes before the callback runs
        if r[0] == "state":  # its own latency (from its rmw receive) is part of the whole path's
            node_latency, fk_mean = float(r[10]), float(r[11])
            assert 0 < fk_mean < node_latency < 1e3 * top and r[12] == "0"  # no FK failure
        else:  # the relay reports nothing on /diagnostics
            assert r[10:13] == ["-", "-", "-"]
        assert (
            0 < float(r[13]) < 400.0
        )  # node CPU %: the node's process did the work (a share of one core)
        assert r[14] in ("yes", "no")

    # 3. end to end: the driver's joint states at its publish rate, plates computed from them
    (js,) = _rows(text, "CAN receive -> /joint_states received here (driver side)")
    (plates,) = _rows(text, "CAN receive -> /state/plates received here (end to end)")
    (plates_rmw,) = _rows(text, "CAN receive -> /state/plates, rmw receive timestamp")
    assert 25.0 <= float(js[2]) <= 55.0  # publish_rate_hz 50
    assert 0 < float(plates[2]) <= float(js[2]) + 1 and plates_rmw[1] == plates[1]
    for r in (js, plates, plates_rmw):
        p50, p99, top = (_ms(c) for c in r[3:6])
        assert (
            0 < p50 <= p99 <= top < 5.0
        )  # s: stamps are CAN receive times on the same (epoch) clock
    assert _ms(js[3]) < _ms(plates[3])  # the state node's hop comes after the driver's

    for verdict in (
        "- plan_pose round trip p50 <= 100 ms:",
        "- state node >= 100 Hz with <= 2 ms latency (with >= 99% delivered): p50 ",
        "- highest rate the state node kept up with (>= 99% delivered):",
    ):
        assert verdict in text and verdict in printed
    assert "; the relay (no FK) at the same rate: p50 " in text


def test_bad_arguments_exit_with_usage(capsys):
    for argv, message in (
        (["--seconds", "-1"], "--seconds: need a positive time"),
        (["--requests", "0"], "--requests: need at least 1"),
        (["--rates", "0"], "--rates: need positive rates"),
        (["--no-comparison"], "unrecognized arguments: --no-comparison"),
    ):
        with pytest.raises(SystemExit) as e:
            bench.main(argv)
        assert e.value.code == 2 and message in capsys.readouterr().err
