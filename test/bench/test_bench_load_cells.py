"""The load-cell benchmark's table (assembler_ros.bench.load_cells) on synthetic rows: the
verdicts follow the measured times, and a fault never reported is a miss."""

from assembler_ros.bench import load_cells

META = {"command": "c", "machine": "m", "wall_time_s": 1.0, "seed": 1, "method": "auto"}


def _offset(k, flag_s, others=()):
    return {
        "trial": k,
        "kind": "offset",
        "leg": "sp1_leg3",
        "force_N": 10.0,
        "flag_s": flag_s,
        "message": None if flag_s is None else "sp1_leg3: offset +10.0 N",
        "other_legs_named": list(others),
        "cleared_s": 0.3,
    }


def _contact(k, stop_s):
    return {
        "trial": k,
        "kind": "contact",
        "goal": [0.0] * 6,
        "force_N": [0.0, 0.0, -30.0],
        "at_s": 1.0,
        "planned_s": 3.0,
        "detect_s": None if stop_s is None else stop_s - 0.02,
        "stop_s": stop_s,
        "rest_s": None if stop_s is None else stop_s + 0.1,
        "latched": None if stop_s is None else "stopped: contact: external force",
        "goal_status": 5,
        "plan": "trust",
    }


def test_the_verdicts_follow_the_times():
    text = load_cells.format_table(META, [_offset(0, 0.3), _contact(0, 0.1)])
    assert text.count("| met |") == 2
    late = load_cells.format_table(META, [_offset(0, 1.2), _contact(0, 0.25)])
    assert late.count("| MISSED |") == 2 and "1200 / 1200" in late
    missed = load_cells.format_table(META, [_offset(0, None), _contact(0, None)])
    assert missed.count("| MISSED |") == 2 and "not flagged" in missed and "not stopped" in missed
    named = load_cells.format_table(META, [_offset(0, 0.3, ["sp0_leg0"])])
    assert "| 1 (0 naming that leg alone) |" in named


def test_the_figure_is_drawn(tmp_path):
    (png,) = load_cells.plot([_offset(0, 0.3), _contact(0, 0.1)], tmp_path)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
