"""The end-to-end identification benchmark's table (assembler_ros.bench.identification) on
synthetic rows: the verdicts follow the errors, and a case that failed is never met."""

from assembler_ros.bench import identification as ident

META = {"command": "assembler bench identification", "machine": "m", "wall_time_s": 1.0}
META["method"] = "auto"


def _row(mass, com, est_mass, est_com, identified=(True, True, True), status="ok"):
    return {
        "mass_kg": mass,
        "com_m": list(com),
        "status": status,
        "message": "fit",
        "est_mass_kg": est_mass,
        "est_com_m": list(est_com),
        "mass_std_kg": 0.001,
        "com_std_m": [1e-5] * 3,
        "identified": list(identified),
        "poses": 3,
        "samples": 300,
    }


def test_errors_count_only_the_identified_components():
    row = _row(5.0, (0.0, 0.0, 0.05), 5.01, (0.001, 0.0, 0.09), identified=(True, True, False))
    mass, com = ident.errors(row)
    assert abs(mass - 0.01) < 1e-12 and abs(com - 0.001) < 1e-12
    assert ident.errors(_row(0.0, (0, 0, 0), 0.0, (0, 0, 0), identified=(False,) * 3))[1] is None


def test_the_verdicts_follow_the_errors():
    good = [_row(2.0, (0.0, 0.0, 0.05), 2.001, (0.0, 0.0, 0.0505))]
    assert "| met |" in ident.format_table(META, good)
    heavy = good + [_row(20.0, (0.0, 0.0, 0.05), 20.06, (0.0, 0.0, 0.05))]
    text = ident.format_table(META, heavy)
    assert "| mass error <= 50 g, every case | 60.00 g | MISSED |" in text
    far = good + [_row(10.0, (0.0, 0.0, 0.05), 10.0, (0.0, 0.0, 0.056))]
    assert "6.000 mm | MISSED |" in ident.format_table(META, far)
    failed = good + [{"mass_kg": 5.0, "com_m": [0, 0, 0], "status": "failed", "message": "x"}]
    text = ident.format_table(META, failed)
    assert text.count("MISSED") == 2 and "| 5 | [0.0, 0.0, 0.0] | failed: x |" in text


def test_the_figure_is_drawn(tmp_path):
    rows = [_row(2.0, (0.0, 0.0, 0.05), 2.001, (0.0, 0.0, 0.0505))]
    (png,) = ident.plot(rows, tmp_path)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
