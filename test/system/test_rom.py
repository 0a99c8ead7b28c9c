"""`assembler rom` (assembler_ros/rom.py): goals on shells, the per-goal task, alpha shapes, the
command."""

import json
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from assembler_ros import rom
from assembler_ros.cli import main
from assembler_ros.core.fk import forward_kinematics
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.transforms import rotation_angle, rotvec_to_matrix

TINY = ["--shells", "2", "--points", "8", "--orientations", "1", "--workers", "1"]  # 12 goals


def test_fibonacci_sphere_is_even():
    pts = rom.fibonacci_sphere(500)
    assert pts.shape == (500, 3)
    assert np.allclose(np.linalg.norm(pts, axis=1), 1.0)
    assert np.linalg.norm(pts.mean(axis=0)) < 1e-2  # no side favoured
    nearest = np.sort(np.linalg.norm(pts[:, None] - pts[None], axis=2), axis=1)[:, 1]
    assert nearest.max() / nearest.min() < 2.0


def test_shells_cover_the_whole_reach_with_even_density(config):
    s = rom.RomSettings(shells=5, points=200)
    height = np.linalg.norm(
        forward_kinematics(config.sp(0), np.full(6, config.length_max)).T_bottom_top[:3, 3]
    )
    assert rom.full_extension_radius(config) == pytest.approx(config.num_sps * height)
    radius = rom.outer_radius(config, s)
    shells = rom.shells(s, radius)
    assert [r for r, _ in shells] == pytest.approx([radius * k / 5 for k in range(1, 6)])
    assert len(shells[-1][1]) == 200 and len(shells[0][1]) == round(200 / 25)
    for r, pts in shells:
        assert np.allclose(np.linalg.norm(pts, axis=1), r)
    moved = rom.RomSettings(centre=(0.1, 0.0, 0.5))
    assert rom.outer_radius(config, moved) == pytest.approx(
        rom.full_extension_radius(config) + math.hypot(0.1, 0.5)
    )


@pytest.mark.parametrize("direction", [(0, 0, 1), (1, 0, 0), (0.3, -0.4, 0.5), (0.2, 0.1, -0.6)])
def test_nominal_orientation_ends_the_arc_from_the_base(direction):
    p = np.array(direction, dtype=float)
    d = p / np.linalg.norm(p)
    z_end = rotvec_to_matrix(rom.nominal_rotvec(p))[:, 2]
    # The arc leaving the base along +z ends along +z reflected about the chord.
    assert np.allclose(z_end, 2 * d[2] * d - np.array([0, 0, 1.0]), atol=1e-12)


def test_goals_are_positions_times_orientations(config):
    s = rom.RomSettings(shells=2, points=8, orientations=3, perturbation=0.2)
    goals = rom.rom_goals(config, s)
    assert [g.index for g in goals] == list(range(len(goals))) and len(goals) == 3 * (4 + 8)
    for g in goals:
        nominal = rotvec_to_matrix(rom.nominal_rotvec(g.goal[:3]))
        angle = rotation_angle(nominal.T @ rotvec_to_matrix(g.goal[3:]))
        assert angle == pytest.approx(0.0 if g.orientation == 0 else 0.2, abs=1e-9)


def test_alpha_shape_volume_is_the_hull_for_a_large_radius_and_leaves_holes():
    rng = np.random.default_rng(0)
    cube = np.vstack(
        [np.array(np.meshgrid(*[[0, 1]] * 3)).reshape(3, -1).T, rng.uniform(0, 1, (200, 3))]
    )
    shape = rom.alpha_shape(cube, np.inf)  # every tetrahedron: the convex hull
    assert shape.volume == pytest.approx(
        ConvexHull(cube).volume, rel=1e-9
    ) and shape.volume == pytest.approx(1.0)
    edges = np.sort(
        np.concatenate([shape.faces[:, [0, 1]], shape.faces[:, [1, 2]], shape.faces[:, [0, 2]]]),
        axis=1,
    )
    assert np.all(np.unique(edges, axis=0, return_counts=True)[1] % 2 == 0)  # a closed boundary
    s = rom.RomSettings(shells=8, points=400, radius=1.0)
    ball = np.vstack([p for _, p in rom.shells(s, 1.0)])
    hollow = ball[np.linalg.norm(ball, axis=1) > 0.45]  # shells from 0.5 m out: a 0.5 m hole
    alpha = rom.ALPHA_SPACINGS * rom.sample_spacing(s, 1.0)
    assert rom.alpha_shape(ball, alpha).volume == pytest.approx(ConvexHull(ball).volume, rel=1e-6)
    assert rom.alpha_shape(hollow, alpha).volume == pytest.approx(
        ConvexHull(ball).volume * (1 - 0.5**3), rel=0.05
    )
    assert rom.alpha_shape(ball[:3], alpha).volume == 0.0
    assert (
        rom.alpha_shape(np.column_stack([rng.uniform(size=(20, 2)), np.zeros(20)]), alpha).volume
        == 0.0
    )


def test_evaluate_goal_under_each_payload(config):
    rest_goal = np.array([0, 0, 4 * config.rest_pose[2], 0, 0, 0])
    row = rom.evaluate_goal(config, (rest_goal, (0.0, config.payload_mass, 40.0), LegLocks()))
    assert row["sik"] == {
        "valid": True,
        "force_valid": True,
        "max_force": pytest.approx(104.2232, abs=1e-3),
    }
    assert row["opt"]["status"] == "optimal" and row["opt"]["valid"] and row["opt"]["force_valid"]
    assert set(row["opt_by_payload"]) == set(row["sik_by_payload"]) == {"0", "5", "40"}
    assert row["opt_by_payload"]["5"]["max_force"] == row["opt"]["max_force"]
    forces = [row["sik_by_payload"][k]["max_force"] for k in ("0", "5", "40")]
    assert forces == sorted(forces)  # a heavier payload loads the legs more
    assert set(row["opt_by_payload"]["40"]) == {"status", "force_valid", "max_force"}


def test_evaluate_goal_with_a_locked_leg(config):
    """Locked at its rest length, the rest goal's SIK stack (the rest stack) keeps the lock
    and OPT holds it; locked elsewhere, SIK cannot, and only OPT's pose counts."""
    rest_goal = np.array([0, 0, 4 * config.rest_pose[2], 0, 0, 0])
    rest = chain_leg_lengths(config, config.rest_plates())
    kept = LegLocks.of(config, {"sp1_leg3": float(rest[1, 3])})
    row = rom.evaluate_goal(config, (rest_goal, (config.payload_mass,), kept))
    assert row["sik"]["valid"] and row["opt"]["valid"]
    assert row["locked_legs"] == {"sp1_leg3": pytest.approx(rest[1, 3])}
    moved = LegLocks.of(config, {"sp1_leg3": float(rest[1, 3]) + 0.02})
    row = rom.evaluate_goal(config, (rest_goal, (config.payload_mass, 40.0), moved))
    assert not row["sik"]["valid"] and not row["sik"]["force_valid"]
    assert not row["sik_by_payload"]["40"]["force_valid"]
    assert row["opt"]["status"] in ("optimal", "valid_over_force_max") and row["opt"]["valid"]


@pytest.mark.slow
def test_rom_command_writes_rows_summary_and_plots_and_resumes(capsys, tmp_path):
    out = tmp_path / "rom"
    assert main(["rom", *TINY, "--payloads", "12", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in (out / rom.ROWS).read_text().splitlines()]
    assert sorted(r["index"] for r in rows) == list(range(12))
    r = rows[0]
    assert {"index", "goal", "shell", "sik", "opt", "opt_by_payload"} <= set(r) and len(
        r["goal"]
    ) == 6
    assert {"valid", "max_force"} <= set(r["sik"]) and set(r["opt"]) == {
        "status",
        "valid",
        "force_valid",
        "max_force",
    }
    assert set(r["opt_by_payload"]) == {"12"}
    summary = json.loads((out / rom.SUMMARY_JSON).read_text())
    assert summary["sampling"]["goals"] == summary["sampling"]["positions"] == 12
    assert [c["payload_kg"] for c in summary["payload_curve"]] == [
        5,
        12,
    ]  # the configured one and --payloads
    assert all(v >= 0 for v in summary["volumes_m3"].values()) and summary["alpha_radius_m"] > 0
    assert len(summary["claims"]) == 3 and "Holds" in (out / rom.SUMMARY_MD).read_text()
    for png in ("fig12_rom.png", "fig2a_force_valid_rom.png", "payload_capacity.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"

    lines = (out / rom.ROWS).read_text().splitlines()
    (out / rom.ROWS).write_text("\n".join(lines[:5]) + "\n" + lines[5][:40])  # killed mid-write
    assert main(["rom", *TINY, "--payloads", "12", "--out", str(out), "--resume"]) == 0
    again = [json.loads(line) for line in (out / rom.ROWS).read_text().splitlines()]
    assert sorted(r["index"] for r in again) == list(range(12))
    assert (out / rom.ROWS).read_text().splitlines()[:5] == lines[:5]
    code = main(
        ["rom", *TINY, "--payloads", "0", "--out", str(out), "--resume"]
    )  # other payloads: refused
    assert code == 2 and "other ROM settings" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--points", "0"], "--points"),
        (["--shells", "0"], "--shells"),
        (["--orientations", "0"], "--orientations"),
        (["--payloads", "5", "-1"], "--payloads"),
        (["--payloads", "nan"], "--payloads"),
        (["--centre", "nan", "0", "0"], "--centre"),
        (["--radius", "0"], "--radius"),
        (["--alpha", "-1"], "--alpha"),
        (["--perturbation", "inf"], "--perturbation"),
        (["--scheduler", "local:zero"], "--scheduler"),
    ],
)
@pytest.mark.usefixtures("no_stray_output")
def test_bad_rom_arguments_are_one_line_exit_2(capsys, tmp_path, argv, needle):
    code = main(["rom", *argv, "--out", str(tmp_path / "rom")])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.startswith("assembler: error:") and needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "rom").exists()
