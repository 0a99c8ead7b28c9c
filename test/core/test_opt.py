"""Force-optimal pose optimisation, OPT (assembler_ros.core.opt and opt_literal).

Every OPT answer is re-checked independently with the numpy core (kinematics, statics)
rather than compared with stored numbers.
"""

import math

import numpy as np
import pytest

from assembler_ros.core import datasets, opt
from assembler_ros.core.config import ConfigError
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.kinematics import (
    LEG_CONSTRAINTS,
    ROTATION_CONSTRAINTS,
    kinematic_violations,
    leg_up_implied,
)
from assembler_ros.core.opt import OptOptions, OptStatus, optimise
from assembler_ros.core.same_sp import same_sp_init
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.transforms import rotvec_to_matrix, taa_to_transform

REST_MAX_FORCE = 104.2232  # N, NOTES.md: the rest stack's SP 0 max force
REFERENCE_TOL = 1e-4  # N, precision of the NOTES.md reference figures (4 decimals)
NO_WORSE_TOL = 1e-6  # N: OPT may not end above a valid start's max force by more than this
FORCE_TOL = 1e-6  # N: reported leg forces vs numpy statics at the returned plates
FORCE_GAP_MAX = 1e-6  # N: solver's force variables vs numpy statics at the answer
FORCE_MAX_TOL = 1e-6  # N: M18 (t <= f_max) holds within the validity tolerance
PARITY_ABS_TOL = 1e-3  # N: reduced vs literal optimum ...
PARITY_REL_TOL = 1e-5  # ... or this relative to it (both solve to IPOPT_TOL 1e-8 scaled)
N_GOALS = 10  # dataset goals per kind
DATASET_SEED = 0
FAR_GOAL = np.array([3.0, 0.0, 4.0, 0.0, 0.0, 0.0])  # |p| = 5 m, beyond 4 x reach_bound (~3.57 m)
SHORT_GOAL = np.array(
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
)  # within the reach bound, too short for 4 SPs

#: Every constraint name the numpy core can report for a stack against a goal.
KNOWN_CONSTRAINTS = (
    set(LEG_CONSTRAINTS)
    | set(ROTATION_CONSTRAINTS)
    | {"base_position", "base_rotation", "end_effector_position", "end_effector_rotation"}
)


def rest_goal(config):
    return np.array([0.0, 0.0, config.num_sps * config.rest_pose[2], 0.0, 0.0, 0.0])


def opt_same(config, goal, **kwargs):
    return optimise(config, goal, same_sp_init(config, goal).T_base_plate, start="same", **kwargs)


def check_independently(config, result, goal):
    """The answer's plates are valid per the numpy core and its numbers are the core's."""
    plates = result.report.T_base_plate
    assert kinematic_violations(config, plates, taa_to_transform(goal)) == []
    np.testing.assert_allclose(
        result.report.leg_forces, leg_forces(config, plates), rtol=0, atol=FORCE_TOL
    )
    assert result.max_force == pytest.approx(
        np.max(np.abs(leg_forces(config, plates))), abs=FORCE_TOL
    )
    assert result.force_gap < FORCE_GAP_MAX


# --- rest goal and dataset goals ---------------------------------------------------


def test_rest_goal_no_worse_than_rest(config):
    goal = rest_goal(config)
    result = opt_same(config, goal)
    assert result.status is OptStatus.OPTIMAL
    check_independently(config, result, goal)
    assert evaluate(config, config.rest_plates()).max_force == pytest.approx(
        REST_MAX_FORCE, abs=REFERENCE_TOL
    )
    assert result.max_force <= REST_MAX_FORCE + REFERENCE_TOL


@pytest.fixture(scope="module")
def dataset_goals(config):
    return {
        kind: [goal for goal, _ in datasets.generate(config, kind, N_GOALS, DATASET_SEED)[0]]
        for kind in ("uniform", "extreme", "repeated")
    }


@pytest.mark.parametrize("kind", ["uniform", "extreme", "repeated"])
def test_dataset_goals_valid_and_no_worse_than_start(config, dataset_goals, kind):
    goals = dataset_goals[kind]
    assert len(goals) == N_GOALS
    valid = 0
    for goal in goals:
        start = evaluate(config, same_sp_init(config, goal).T_base_plate, taa_to_transform(goal))
        result = opt_same(config, goal)
        if not result.report.valid:
            continue
        valid += 1
        assert result.status in (OptStatus.OPTIMAL, OptStatus.OVER_FORCE_MAX)
        assert (result.status is OptStatus.OPTIMAL) == (result.max_force <= config.force_max)
        check_independently(config, result, goal)
        if start.valid:
            assert result.max_force <= start.max_force + NO_WORSE_TOL
    assert valid == len(goals)  # every generated goal is reachable (its GEN stack reaches it)


# --- M18 ---------------------------------------------------------------------------


def test_enforce_force_max_on_force_valid_goal(config, dataset_goals):
    """A force-valid goal whose same-SP start is over f_max: the bound has work to do."""

    def start_force(goal):
        return evaluate(
            config, same_sp_init(config, goal).T_base_plate, taa_to_transform(goal)
        ).max_force

    candidates = [g for g in dataset_goals["uniform"] if start_force(g) > config.force_max]
    goal = next(g for g in candidates if opt_same(config, g).report.force_valid)
    result = opt_same(config, goal, options=OptOptions(enforce_force_max=True))
    assert result.status is OptStatus.OPTIMAL
    check_independently(config, result, goal)
    assert result.max_force <= config.force_max + FORCE_MAX_TOL


def test_enforce_force_max_never_returns_over_force_max(config, dataset_goals):
    """A goal whose optimum exceeds f_max: with M18 the answer is not reported as force-valid."""
    over = [
        g
        for g in dataset_goals["uniform"]
        if opt_same(config, g).status is OptStatus.OVER_FORCE_MAX
    ]
    assert over  # uniform seed 0 has one; without it this test checks nothing
    result = opt_same(config, over[0], options=OptOptions(enforce_force_max=True))
    assert not result.report.force_valid
    assert result.status is not OptStatus.OPTIMAL
    # With M18 no valid pose above f_max may come back: the goal has none at or below it.
    assert not (result.report.valid and result.max_force > config.force_max + FORCE_MAX_TOL)
    assert result.status is OptStatus.INFEASIBLE


# --- unreachable goals ---------------------------------------------------------------


@pytest.mark.parametrize("formulation", ["reduced", "literal"])
def test_goal_beyond_reach(config, formulation):
    assert np.linalg.norm(FAR_GOAL[:3]) > config.num_sps * opt.reach_bound(config)
    result = opt_same(config, FAR_GOAL, formulation=formulation)
    assert result.status is OptStatus.INFEASIBLE
    assert result.iterations == 0  # rejected up front, no IPOPT run
    assert any("reach" in b for b in result.binding)
    assert not result.report.valid


@pytest.mark.parametrize("formulation", ["reduced", "literal"])
def test_short_goal_within_reach_is_infeasible(config, formulation):
    assert np.linalg.norm(SHORT_GOAL[:3]) < config.num_sps * opt.reach_bound(config)
    assert (
        SHORT_GOAL[2] < config.num_sps * config.length_min
    )  # 4 legs end to end cannot be this short
    result = opt_same(config, SHORT_GOAL, formulation=formulation)
    assert result.status is OptStatus.INFEASIBLE
    assert not result.report.valid
    assert result.binding
    assert set(result.binding) <= KNOWN_CONSTRAINTS
    assert "leg_length_min" in result.binding


# --- a solver that did not run ---------------------------------------------------------


class _SolverWithoutIterate:
    """IPOPT failing before its first iterate, every time: no usable point, 0 iterations."""

    def __init__(self, nx):
        self.nx = nx

    def __call__(self, **_):
        return {"x": np.full(self.nx, np.nan)}

    def stats(self):
        return {"return_status": "Invalid_Number_Detected", "iter_count": 0}


def check_unsolved(config, result, status):
    """The start stack came back unsolved: a failure, however valid and light it is."""
    assert result.report.valid and result.max_force <= config.force_max  # it used to pass
    assert result.status is OptStatus.SOLVER_FAILURE
    assert result.solver_status == status
    assert result.iterations == 0
    assert len(result.binding) == 1 and result.binding[0].startswith("unsolved: ")
    np.testing.assert_array_equal(result.report.T_base_plate[:-1], config.rest_plates()[:-1])


def test_no_ipopt_run_is_a_solver_failure(config):
    goal = rest_goal(config)
    result = optimise(config, goal, config.rest_plates(), OptOptions(max_iterations=0))
    check_unsolved(config, result, "Not_Started")
    assert result.to_document(goal)["status"] == "solver_failure"


def test_ipopt_failing_at_once_every_run_is_a_solver_failure(config, monkeypatch):
    monkeypatch.setattr(
        opt.ReducedModel, "solver", lambda self, max_iter: _SolverWithoutIterate(self.nx)
    )
    result = optimise(config, rest_goal(config), config.rest_plates())
    check_unsolved(config, result, "Invalid_Number_Detected")


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "goal",
    [
        [0.0, 0.0, 2.0, math.nan, 0.0, 0.0],
        [0.0, 0.0, math.inf, 0.0, 0.0, 0.0],
        [0.0, 0.0, 2.0, 0.0, 0.0],
    ],
    ids=["nan", "inf", "five_numbers"],
)
def test_bad_goal_raises(config, goal):
    with pytest.raises(ValueError):
        optimise(config, goal, config.rest_plates())


def test_negative_payload_is_config_error(config):
    with pytest.raises(ConfigError):
        optimise(config.replace(payload_mass=-1.0), rest_goal(config), config.rest_plates())


def test_unknown_formulation_raises(config):
    with pytest.raises(ValueError, match="formulation"):
        optimise(config, rest_goal(config), config.rest_plates(), formulation="qcqp")


# --- reduced vs literal ---------------------------------------------------------------

# Both formulations are the same NLP (the literal one adds auxiliary variables pinned by
# equalities), started from the same same-SP plates, so both should reach the same local
# optimum. The max-|force| problem can have several local optima on hard goals (on one
# Repeated goal the two land about 14 N apart), so these goals are fixed: moderate poses
# (uniform dataset goals, rounded) on which both formulations report "optimal".
PARITY_GOALS = [
    np.array([0.1907, -0.0796, 1.8452, -0.3349, 0.7096, -1.7021]),
    np.array([0.7048, 0.5027, 1.5043, -1.107, -0.2816, -2.3901]),
    np.array([-0.1138, -0.0512, 1.7564, 0.586, 0.6208, -2.7918]),
]


@pytest.mark.parametrize("goal", PARITY_GOALS, ids=["goal0", "goal1", "goal2"])
def test_literal_matches_reduced(config, goal):
    reduced = opt_same(config, goal)
    literal = opt_same(config, goal, formulation="literal")
    assert reduced.status is OptStatus.OPTIMAL
    assert literal.status is OptStatus.OPTIMAL
    check_independently(config, literal, goal)
    assert literal.max_force == pytest.approx(
        reduced.max_force, abs=PARITY_ABS_TOL, rel=PARITY_REL_TOL
    )


# --- leg-up constraint --------------------------------------------------------------------

N_DIRECTIONS = 360  # leg directions on the cone of half-angle angle_max about a rest leg


def cone_directions(rest_hat, half_angle):
    """Unit vectors at exactly half_angle from rest_hat (the worst case of the angle test)."""
    a = np.cross(rest_hat, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    v0 = rotvec_to_matrix(a * half_angle) @ rest_hat
    phi = np.linspace(0.0, 2 * np.pi, N_DIRECTIONS, endpoint=False)[:, None]
    k = rest_hat  # Rodrigues about rest_hat, every phi at once
    return v0 * np.cos(phi) + np.cross(k, v0) * np.sin(phi) + k * (k @ v0) * (1 - np.cos(phi))


@pytest.mark.parametrize("angle_deg, implied", [(None, True), (85.0, False)])
def test_leg_up_implied(config, angle_deg, implied):
    cfg = config if angle_deg is None else config.replace(angle_max=np.radians(angle_deg))
    for sp in cfg.sps:
        assert leg_up_implied(sp) is implied
        # The claim itself: a leg at angle_max from its rest direction points up iff implied.
        lowest = min(
            float(np.min(cone_directions(r / np.linalg.norm(r), sp.angle_max)[:, 2]))
            for r in sp.rest_legs
        )
        assert (lowest > 0) is implied


def test_leg_up_rows_added_when_not_implied(config):
    """With a wide angle limit the reduced model carries eq. 11: one more row per leg."""
    wide = config.replace(angle_max=np.radians(85.0))
    rows = opt.reduced_model(config).gbounds(OptOptions())[1].size
    assert opt.reduced_model(wide).gbounds(OptOptions())[1].size == rows + 6 * config.num_sps


# --- result document ----------------------------------------------------------------------

RESULT_KEYS = {
    "goal",
    "status",
    "start",
    "iterations",
    "solve_time",
    "solver_status",
    "binding",
    "force_gap",
    "pose",
}
POSE_KEYS = {
    "plates",
    "leg_lengths",
    "leg_forces",
    "max_force",
    "valid",
    "force_valid",
    "violations",
}


@pytest.mark.parametrize("which", ["rest", "short"])
def test_result_document(config, which):
    goal = rest_goal(config) if which == "rest" else SHORT_GOAL
    result = opt_same(config, goal)
    doc = result.to_document(goal)
    assert set(doc) == RESULT_KEYS
    assert set(doc["pose"]) == POSE_KEYS
    assert doc["goal"] == goal.tolist()
    assert doc["status"] == result.status.value
    assert doc["start"] == "same"
    assert doc["binding"] == list(result.binding)
    assert len(doc["pose"]["plates"]) == config.num_sps + 1
    assert doc["force_gap"] is None or math.isfinite(doc["force_gap"])
