"""The Figure 9 bench (assembler_ros.bench.bent_over): the opposite goal, the plan, the outputs.

The full motion plans in a few seconds, so the tests run it as the bench does.
"""

import math

import numpy as np
import pytest

from assembler_ros.bench import bent_over, raw
from assembler_ros.core.kinematics import VALIDITY_TOL, end_effector_error
from assembler_ros.core.opt import OptStatus
from assembler_ros.core.planner import PlanStatus
from assembler_ros.core.same_sp import BENT_OVER_GOAL
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.transforms import make_transform, rot_z, taa_to_transform
from assembler_ros.core.trust_region import PATH_FORCE_TOL

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"  # the 8 bytes every PNG file starts with
MIN_PNG_BYTES = 10_000  # a drawn figure, not just a header
GOAL_TOL = 1e-12  # m and rotation-matrix entries: the opposite goal is built exactly
COMMAND = "assembler bench bent-over --out test"


@pytest.fixture(scope="module")
def result(config):
    return bent_over.run(config)


@pytest.fixture(scope="module")
def out_dir(config, tmp_path_factory):
    out = tmp_path_factory.mktemp("bent_over")
    assert bent_over.main(config, out, COMMAND) == 0
    return out


def test_opposite_goal_is_the_goal_turned_180_deg_about_base_z():
    T = taa_to_transform(np.array(BENT_OVER_GOAL))
    T_opp = taa_to_transform(bent_over.opposite_goal(np.array(BENT_OVER_GOAL)))
    Rz = rot_z(math.pi)
    turn = make_transform(Rz, np.zeros(3))
    np.testing.assert_allclose(T_opp, turn @ T @ turn.T, atol=GOAL_TOL)
    # x -> -x, y -> -y, height kept; the end effector's approach axis turns with it
    np.testing.assert_allclose(T_opp[:3, 3], T[:3, 3] * [-1, -1, 1], atol=GOAL_TOL)
    np.testing.assert_allclose(T_opp[:3, 2], Rz @ T[:3, 2], atol=GOAL_TOL)
    # twice round is the identity
    twice = bent_over.opposite_goal(bent_over.opposite_goal(np.array(BENT_OVER_GOAL)))
    np.testing.assert_allclose(taa_to_transform(twice), T, atol=GOAL_TOL)


def test_both_endpoints_are_force_optimal_opt_poses(result):
    for end in (result.start, result.end):
        assert end.status is OptStatus.OPTIMAL, end.binding
        assert end.report.valid and end.report.force_valid


def test_every_trust_region_waypoint_is_valid_and_the_last_reaches_the_goal(result):
    trust = result.plans["trust"]
    assert trust.status is PlanStatus.OK, trust.reason
    assert trust.path is not None
    assert all(r.valid for r in trust.path.reports)
    dp, dr = end_effector_error(
        trust.path.reports[-1].T_base_plate[-1], taa_to_transform(result.end_goal)
    )
    assert dp <= VALIDITY_TOL and dr <= VALIDITY_TOL
    np.testing.assert_array_equal(
        trust.path.reports[0].T_base_plate, result.start.report.T_base_plate
    )


def test_trust_region_dense_path_stays_within_the_endpoints_max(config, result):
    """What the driver executes: every dense waypoint of the Figure 9 motion, re-checked
    here, within the endpoints' max |force| plus PATH_FORCE_TOL."""
    trust = result.plans["trust"]
    ends = max(result.start.report.max_force, result.end.report.max_force)
    for k, report in enumerate(trust.path.reports):
        assert np.abs(leg_forces(config, report.T_base_plate)).max() <= ends + PATH_FORCE_TOL, k


def test_naive_plan_joins_the_same_endpoints(result):
    naive = result.plans["naive"]
    assert naive.status is PlanStatus.OK, naive.reason
    assert naive.path is not None
    np.testing.assert_array_equal(
        naive.path.reports[-1].T_base_plate, result.end.report.T_base_plate
    )


def test_rows_hold_every_waypoint_and_rebuild_results_md(out_dir):
    rows = raw.read_rows(out_dir / bent_over.WAYPOINTS)
    assert rows[0]["kind"] == "header"
    waypoints = [r for r in rows if r["kind"] == "waypoint"]
    for method in bent_over.METHODS:
        mine = [r for r in waypoints if r["method"] == method]
        assert [r["index"] for r in mine] == list(range(len(mine)))
        assert mine[-1]["distance"] == 0.0  # measured to the path's own last pose
        assert all(r["valid"] for r in mine)
    text = (out_dir / bent_over.RESULTS).read_text()
    assert bent_over.summary_from_rows(rows, COMMAND) == text
    assert f"Command: `{COMMAND}`" in text


def test_figure_is_a_png(out_dir):
    data = (out_dir / bent_over.FIGURE).read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > MIN_PNG_BYTES
