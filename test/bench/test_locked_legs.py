"""The locked-legs study (assembler_ros.bench.locked_legs): its cases, its table, a tiny run."""

import numpy as np
import pytest

from assembler_ros import batch
from assembler_ros.bench import locked_legs, raw, report
from assembler_ros.core.kinematics import chain_leg_lengths

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_cases_cover_every_leg_alone_twice_pairs_and_whole_sps(config):
    cases = locked_legs.lock_cases(config)
    n_legs = 6 * config.num_sps
    groups = [c.split(":")[0] for c in cases]
    assert groups[0] == locked_legs.BASELINE and not cases[locked_legs.BASELINE]
    assert groups.count("rest") == groups.count("quarter") == n_legs
    assert groups.count("pair") == (config.num_sps - 1) * len(locked_legs.PAIR_LEGS)
    assert groups.count("sp") == config.num_sps
    rest = chain_leg_lengths(config, config.rest_plates()).ravel()
    for name, locks in cases.items():
        kind = name.split(":")[0]
        assert (
            len(locks.held) == {"baseline": 0, "rest": 1, "quarter": 1, "pair": 2, "sp": 6}[kind]
        )
        for k, length in locks.held:
            sp = config.sp(k // 6)
            if kind == "quarter":
                assert length == pytest.approx(
                    sp.length_min + 0.25 * (sp.length_max - sp.length_min)
                )
            else:
                assert length == pytest.approx(rest[k])
        if kind == "pair":  # two different SPs
            assert len({k // 6 for k, _ in locks.held}) == 2


def _row(case, valid, force_valid, kind="uniform"):
    return {"dataset": kind, "index": 0, "case": case, "valid": valid, "force_valid": force_valid}


def test_summary_gives_mean_worst_and_best_of_a_group_beside_the_baseline():
    rows = [_row("baseline", True, True), _row("baseline", True, False)]
    rows += [_row("rest:sp0_leg0", True, True), _row("rest:sp0_leg0", True, True)]
    rows += [_row("rest:sp0_leg1", False, False), _row("rest:sp0_leg1", True, False)]
    meta = {
        "command": "test",
        "machine": "m",
        "where": "here",
        "wall_time_s": 1.0,
        "n": 2,
        "seed": 1,
        "payload_kg": 5.0,
        "force_max_n": 889.6,
    }
    text = locked_legs.format_table(meta, rows)
    (base,) = [line for line in text.splitlines() if line.startswith("| unlocked baseline")]
    assert "100.0 / 50.0" in base
    (rest,) = [
        line for line in text.splitlines() if line.startswith("| one leg locked at its rest")
    ]
    cells = [c.strip() for c in rest.strip("|").split("|")]
    assert cells[1:5] == ["2", "75.0 / 50.0", "50.0 / 0.0 (sp0_leg1)", "100.0 / 100.0 (sp0_leg0)"]
    assert "| rest | sp0_leg1 | 50.0 | 0.0 |" in text


def test_a_tiny_run_writes_rows_table_and_figure_that_rebuild(config, tmp_path):
    where = batch.parse_scheduler(None, 1)
    assert locked_legs.main(config, tmp_path, "test", 1, 3, where) == 0
    rows = raw.read_rows(tmp_path / locked_legs.ROWS)
    assert len(rows) == 2 * len(locked_legs.lock_cases(config))  # one goal per dataset
    assert all(np.isfinite(r["max_force"]) for r in rows)
    assert (tmp_path / locked_legs.FIGURE).read_bytes()[:8] == PNG_MAGIC
    table, text, figures = report.rebuild(tmp_path, tmp_path / "figures")
    assert table == tmp_path / locked_legs.TABLE and text == table.read_text()
    assert [p.read_bytes()[:8] for p in figures] == [PNG_MAGIC]
