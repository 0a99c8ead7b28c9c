"""Locked legs (assembler_ros.core.locks) in OPT and the trajectory planners.

Each kind of lock (one leg at its rest length, one at L_min + 25 % of the stroke, two legs
in different SPs, a whole SP) is solved by OPT on a few goals and re-checked with the
numpy core: every locked leg at its length to LOCK_TEST_TOL, the pose valid. Both
trajectory planners keep a locked leg at its length at every dense waypoint.
"""

import math

import numpy as np
import pytest

from assembler_ros.core._casadi import ca
from assembler_ros.core.kinematics import chain_leg_lengths, kinematic_violations
from assembler_ros.core.locks import LegLocks, onto_locks
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions, OptStatus, optimise
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.core.same_sp import BENT_OVER_GOAL, same_sp_init
from assembler_ros.core.symbolic import validity_rows
from assembler_ros.core.transforms import taa_to_transform

LOCK_TEST_TOL = 1e-6  # m: the 1 um
GOALS = (
    np.array([0.2, 0.1, 1.8, 0.1, 0.2, 0.0]),
    np.array([-0.3, 0.2, 1.6, -0.3, 0.1, 0.4]),
    np.array([0.1, -0.4, 1.5, 0.4, -0.2, -0.2]),
)
START_GOAL = np.array([0.2, 0.1, 1.8, 0.1, 0.2, 0.0])
END_GOAL = np.array([-0.1, 0.3, 1.7, -0.2, 0.1, 0.3])


def rest_lengths(config):
    return chain_leg_lengths(config, config.rest_plates())


def quarter_stroke(config, i):
    sp = config.sp(i)
    return sp.length_min + 0.25 * (sp.length_max - sp.length_min)


LOCK_KINDS = {
    "one_leg_rest": lambda c: {"sp1_leg3": float(rest_lengths(c)[1, 3])},
    "one_leg_quarter": lambda c: {"sp2_leg0": quarter_stroke(c, 2)},
    "two_legs_two_sps": lambda c: {
        "sp0_leg1": float(rest_lengths(c)[0, 1]),
        "sp3_leg4": float(rest_lengths(c)[3, 4]),
    },
    "whole_sp": lambda c: {f"sp2_leg{j}": float(rest_lengths(c)[2, j]) for j in range(6)},
}


def test_locks_from_names_are_sorted_flat_indices(config):
    locks = LegLocks.of(config, {"sp2_leg0": 0.45, "sp0_leg5": 0.47})
    assert locks.held == ((5, 0.47), (12, 0.45))
    assert locks.names(config.num_sps) == {"sp0_leg5": 0.47, "sp2_leg0": 0.45}
    assert locks.describe(config.num_sps) == "sp0_leg5=0.4700 m, sp2_leg0=0.4500 m"
    assert not LegLocks() and locks
    assert LegLocks().describe(config.num_sps) == "none"


@pytest.mark.parametrize(
    "lengths, words",
    [
        ({"sp9_leg0": 0.45}, "sp9_leg0"),
        ({"leg3": 0.45}, "leg3"),
        ({"sp1_leg3": math.nan}, "finite"),
        ({"sp1_leg3": "0.45"}, "finite"),
        ({"sp1_leg3": 10.0}, "outside the stroke"),
        ({"sp1_leg3": 0.0}, "outside the stroke"),
    ],
)
def test_bad_locks_are_errors_naming_the_problem(config, lengths, words):
    with pytest.raises(ValueError, match=words):
        LegLocks.of(config, lengths)


def test_broken_names_legs_off_their_length(config):
    lengths = rest_lengths(config)
    locks = LegLocks.of(config, {"sp1_leg3": float(lengths[1, 3])})
    assert locks.broken(config.num_sps, lengths) == []
    moved = lengths.copy()
    moved[1, 3] += 2 * LOCK_TEST_TOL
    (text,) = locks.broken(config.num_sps, moved)
    assert text.startswith("sp1_leg3 at")


def test_rows_pin_exactly_the_locked_squared_lengths(config):
    plates = same_sp_init(config, GOALS[0]).T_base_plate
    rows = validity_rows(config, [(ca.DM(T[:3, :3]), ca.DM(T[:3, 3])) for T in plates])
    locks = LegLocks.of(config, {"sp1_leg3": 0.46, "sp3_leg0": 0.5})
    lb, ub = rows.bounds(0.0, locks)
    free_lb, free_ub = rows.bounds(0.0)
    pinned = {int(rows.lengths[1, 3]): 0.46**2, int(rows.lengths[3, 0]): 0.5**2}
    for r in range(len(lb)):
        if r in pinned:
            assert lb[r] == ub[r] == pytest.approx(pinned[r], rel=1e-15)
        else:
            assert lb[r] == free_lb[r] and ub[r] == free_ub[r]
    # the length rows are the squared leg lengths, in flat leg order
    g = np.asarray(rows.g, dtype=float).ravel()
    np.testing.assert_allclose(g[rows.lengths], chain_leg_lengths(config, plates) ** 2)


@pytest.mark.parametrize("kind", sorted(LOCK_KINDS))
def test_opt_keeps_every_locked_leg_and_is_valid(config, kind):
    locks = LegLocks.of(config, LOCK_KINDS[kind](config))
    for goal in GOALS:
        result = solve(config, PoseRequest(goal, options=OptOptions(locks=locks)))
        assert result.status in (OptStatus.OPTIMAL, OptStatus.OVER_FORCE_MAX), result.binding
        plates = result.report.T_base_plate
        assert kinematic_violations(config, plates, taa_to_transform(goal)) == []
        lengths = chain_leg_lengths(config, plates).ravel()
        for k, held in locks.held:
            assert abs(lengths[k] - held) <= LOCK_TEST_TOL, (kind, k)


def test_a_start_off_the_locks_says_so(config):
    locks = LegLocks.of(config, {"sp2_leg0": quarter_stroke(config, 2)})
    result = solve(config, PoseRequest(GOALS[0], options=OptOptions(locks=locks)))
    assert result.start.startswith("same (off the locked lengths")


def test_two_whole_sps_locked_far_from_the_goal_is_a_clear_infeasible_status(config):
    rest = rest_lengths(config)
    locks = LegLocks.of(
        config, {f"sp{i}_leg{j}": float(rest[i, j]) for i in (0, 1) for j in range(6)}
    )
    result = solve(config, PoseRequest(np.array(BENT_OVER_GOAL), options=OptOptions(locks=locks)))
    assert result.status in (OptStatus.INFEASIBLE, OptStatus.SOLVER_FAILURE)
    assert result.binding  # what is violated, the locked legs included where they moved


def test_the_literal_formulation_refuses_locks(config):
    locks = LegLocks.of(config, {"sp1_leg3": 0.47})
    start = same_sp_init(config, GOALS[0]).T_base_plate
    with pytest.raises(ValueError, match="reduced formulation"):
        optimise(config, GOALS[0], start, OptOptions(locks=locks), formulation="literal")


@pytest.mark.parametrize("method", ["naive", "trust"])
def test_planners_keep_a_locked_leg_at_every_waypoint(config, method):
    held = float(rest_lengths(config)[1, 3])
    locks = LegLocks.of(config, {"sp1_leg3": held})
    result = plan(config, END_GOAL, START_GOAL, PlanSettings(method=method, locks=locks))
    assert result.status is PlanStatus.OK, result.reason
    lengths = result.path.leg_lengths[:, 1, 3]
    assert np.abs(lengths - held).max() <= LOCK_TEST_TOL
    assert all(r.valid for r in result.path.reports)


def test_a_start_that_breaks_a_lock_is_refused_naming_the_leg(config):
    start = solve(config, PoseRequest(START_GOAL)).report.T_base_plate
    held = float(chain_leg_lengths(config, start)[1, 3]) + 0.01
    locks = LegLocks.of(config, {"sp1_leg3": held})
    result = plan(config, END_GOAL, start, PlanSettings(method="trust", locks=locks))
    assert result.status is PlanStatus.START_INFEASIBLE
    assert "locked leg sp1_leg3" in result.reason


def test_a_measured_stack_is_moved_onto_its_locks_within_the_tolerance(config):
    plates = solve(config, PoseRequest(GOALS[0])).report.T_base_plate
    lengths = chain_leg_lengths(config, plates)
    off = 3e-4  # m: the locked leg measured this far from its held length
    locks = LegLocks.of(config, {"sp2_leg4": float(lengths[2, 4]) + off})
    moved = onto_locks(config, plates, locks, tolerance=1e-3)
    new = chain_leg_lengths(config, moved)
    assert abs(new[2, 4] - locks.held[0][1]) <= LOCK_TEST_TOL
    others = np.ones_like(new, dtype=bool)
    others[2, 4] = False
    assert np.abs(new - lengths)[others].max() <= LOCK_TEST_TOL  # the other legs stay
    np.testing.assert_allclose(moved[:3], plates[:3], atol=1e-12)  # SPs below it untouched
    with pytest.raises(ValueError, match="sp2_leg4"):
        onto_locks(config, plates, locks, tolerance=1e-4)
    np.testing.assert_array_equal(onto_locks(config, plates, LegLocks(), 1e-4), plates)
