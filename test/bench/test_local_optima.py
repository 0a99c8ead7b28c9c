"""The local-optima study (paper Section 2.5, Figure 4): a tiny end-to-end run, and the
grouping, symmetry and start-draw rules it rests on."""

import numpy as np
import pytest

from assembler_ros.bench import local_optima as lo
from assembler_ros.core.chain import plates_from_taa
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.transforms import (
    matrix_to_rotvec,
    rot_z,
    rotvec_to_matrix,
    taa_to_transform,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
STARTS = 6  # per sampling: 18 OPT solves of a 2-SP stack, ~1 s
FORCE_TOL = 1e-6  # N: a row's max force against the numpy statics of its own pose
ANGLE_TOL = 1e-12  # rad: pair_distances on a known small rotation
# N: a 120 deg conjugate's forces; the joint tables are symmetric to 6 decimals only
SYMMETRY_FORCE_TOL = 1e-2


@pytest.fixture(scope="module")
def study(config, tmp_path_factory):
    out = tmp_path_factory.mktemp("optima")
    assert lo.main(config, out, "assembler bench optima --starts 6 --seed 3", STARTS, 3) == 0
    return out, lo.read_rows(out / "starts.jsonl")


def test_rows_cover_every_start_of_every_sampling(study):
    _, rows = study
    header, starts = rows[0], rows[1:]
    assert header["kind"] == "header"
    assert header["command"] == "assembler bench optima --starts 6 --seed 3"
    assert [(r["sampling"], r["index"]) for r in starts] == [
        (s.label, k) for s in lo.SAMPLINGS for k in range(STARTS)
    ]


def test_every_optimum_is_a_valid_pose_at_the_goal(config, study):
    _, rows = study
    two = lo.two_sp_config(config)
    goal = np.array(lo.GOAL)
    reached = [r for r in rows[1:] if r["optimum"] is not None]
    assert reached, "no start reached an optimum"
    for r in reached:
        plates = plates_from_taa(np.array([np.zeros(6), r["middle_taa"], goal]))
        report = evaluate(two, plates, taa_to_transform(goal))
        assert report.valid, report.violations
        assert report.max_force == pytest.approx(r["max_force"], abs=FORCE_TOL)
        assert r["status"] in lo.VALID


def test_optimum_ids_count_up_by_force(study):
    _, rows = study
    for s in lo.SAMPLINGS:
        starts = [r for r in rows[1:] if r["sampling"] == s.label]
        optima = lo._optimum_table(starts)
        assert [o.id for o in optima] == list(range(len(optima)))
        forces = [o.max_force for o in optima]
        assert forces == sorted(forces)
        assert sum(o.starts for o in optima) == sum(r["optimum"] is not None for r in starts)


def test_results_md_is_rebuilt_from_the_rows_alone(study):
    out, rows = study
    text = (out / "results.md").read_text()
    assert lo.summary_from_rows(rows) == text
    assert "assembler bench optima --starts 6 --seed 3" in text


def test_figure_is_a_png(study, tmp_path):
    out, rows = study
    assert (out / "fig4_local_optima.png").read_bytes()[:8] == PNG_MAGIC
    again = lo.figure_from_rows(rows, tmp_path / "again.png")  # from the rows alone
    assert again.stat().st_size > 1000 and again.read_bytes()[:8] == PNG_MAGIC


def _rotated(taa, angle, axis=(0.3, -0.5, 0.8)):
    """taa with its rotation composed with a rotation of ``angle`` rad about ``axis``."""
    axis = np.asarray(axis) / np.linalg.norm(axis)
    R = rotvec_to_matrix(np.asarray(taa[3:])) @ rotvec_to_matrix(angle * axis)
    return np.concatenate([taa[:3], matrix_to_rotvec(R)])


MIDDLE = np.array([0.2663, -0.1221, 0.3351, 0.0, -0.009, 0.0146])  # m, rad


def test_grouping_within_and_beyond_the_tolerance():
    ptol, rtol = lo.POSITION_TOL, lo.ROTATION_TOL
    shift = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    taas = np.array(
        [
            MIDDLE,
            MIDDLE,  # identical: same optimum
            MIDDLE + 0.5 * ptol * shift,  # inside both tolerances: same
            _rotated(MIDDLE, 0.5 * rtol),  # inside: same
            MIDDLE + 3.0 * ptol * shift,  # position beyond: another optimum
            _rotated(MIDDLE, 3.0 * rtol),  # rotation beyond: another
        ]
    )
    ids = lo.optimum_ids(taas, np.full(len(taas), 400.0), ptol, rtol)
    assert ids[0] == ids[1] == ids[2] == ids[3]
    assert len({ids[0], ids[4], ids[5]}) == 3


def test_grouping_is_single_linkage_and_numbered_by_force():
    step = np.array([0.8 * lo.POSITION_TOL, 0, 0, 0, 0, 0])
    chain = np.array([MIDDLE, MIDDLE + step, MIDDLE + 2 * step])  # ends 1.6 tol apart
    far = MIDDLE + np.array([0.1, 0, 0, 0, 0, 0])
    ids = lo.optimum_ids(
        np.vstack([chain, far]),
        np.array([500.0, 500.0, 500.0, 450.0]),
        lo.POSITION_TOL,
        lo.ROTATION_TOL,
    )
    assert ids.tolist() == [1, 1, 1, 0]  # the chain is one optimum; the lower force is id 0


def test_pair_distances_resolve_small_angles():
    angle = 1e-6  # rad: arccos of a trace would give ~1e-8 noise here
    dp, dr = lo.pair_distances(np.array([MIDDLE, _rotated(MIDDLE, angle)]))
    assert dp[0, 1] == 0.0
    assert dr[0, 1] == pytest.approx(angle, abs=ANGLE_TOL)


def test_the_120_degree_conjugate_is_the_same_physical_stack(config, study):
    """The symmetry that symmetry_classes assumes: same max force, another pose, one class."""
    _, rows = study
    assert lo.c3_symmetric(rows[0])
    two = lo.two_sp_config(config)
    goal = np.array(lo.GOAL)
    Rz = np.kron(np.eye(2), rot_z(lo.C3_ANGLE))
    image = Rz @ MIDDLE
    forces = [
        evaluate(two, plates_from_taa(np.array([np.zeros(6), m, goal]))).max_force
        for m in (MIDDLE, image)
    ]
    assert forces[0] == pytest.approx(forces[1], abs=SYMMETRY_FORCE_TOL)
    optima = [
        lo.Optimum(k, f, 1, tuple(m)) for k, (f, m) in enumerate(zip(forces, (MIDDLE, image)))
    ]
    far = lo.Optimum(2, 600.0, 1, tuple(MIDDLE + np.array([0, 0, 0.05, 0, 0, 0])))
    assert lo.symmetry_classes(optima + [far]).tolist() == [0, 0, 1]


def test_two_sp_config(config):
    with pytest.raises(ValueError, match="plate_masses"):
        config.replace(num_sps=2)  # the plate masses must shrink with the chain
    two = lo.two_sp_config(config)
    assert two.num_sps == 2 and len(two.sps) == 2
    assert two.plate_masses.tolist() == [
        config.plate_masses[0],
        config.plate_masses[1],
        config.plate_masses[-1],
    ]


def test_samplings_scale_the_same_draws():
    goal = np.array(lo.GOAL)
    centre = np.concatenate([0.5 * goal[:3], np.zeros(3)])
    unit = [
        (lo.start_poses(goal, 5, 7, s) - centre) / np.repeat([s.sigma_pos, s.sigma_rot], 3)
        for s in lo.SAMPLINGS
    ]
    for u in unit[1:]:
        np.testing.assert_allclose(u, unit[0], rtol=1e-12)
