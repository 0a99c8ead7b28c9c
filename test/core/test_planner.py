"""Trajectory planning front end (assembler_ros.core.planner) and the plan's documents
(assembler_ros.core.plan_document).

Every waypoint of every plan is re-checked independently with the numpy core
(kinematics, statics): zero invalid waypoints labelled valid. Plans are made once per
(case, method) and shared by the tests.
"""

import json

import numpy as np
import pytest

from assembler_ros.cli import BENT_OVER_GOAL
from assembler_ros.core import datasets, trust_region
from assembler_ros.core.kinematics import (
    VALIDITY_TOL,
    chain_leg_lengths,
    end_effector_error,
    kinematic_violations,
)
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.path_timing import hermite
from assembler_ros.core.plan_document import joint_names, joint_trajectory, to_trajectory_document
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.trajectory import WAYPOINT_SPACING
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.core.trust_region import PATH_FORCE_TOL, TrustRegionSettings

GOAL_TOL = 1e-6  # m and rad: the last waypoint reaches the goal (NOTES.md validity tolerance)
FORCE_TOL = 1e-9  # N: reported waypoint forces vs numpy statics at the same plates
LENGTH_TOL = 1e-12  # m: reported leg lengths vs numpy IK at the same plates
SPACING_TOL = 1e-9  # m: consecutive waypoints at most the spacing apart (no N1 fallbacks here)
LIMIT_RTOL = 1e-9  # relative: sampled leg velocity / acceleration over the limit by rounding only
SAMPLES_PER_SEGMENT = 20
DATASET_SEED = 0  # uniform stacks 0-1, 2-3, 4-5 as start-goal pairs
N_DATASET_PAIRS = 3

FIG9_GOAL = np.array(BENT_OVER_GOAL)
FIG9_START = FIG9_GOAL * [-1, -1, 1, 1, 1, 1]  # the opposite bent-over pose
FAR_START = np.array([3.0, 0.0, 4.0, 0.0, 0.0, 0.0])  # |p| = 5 m, beyond 4 x the reach bound
SHORT_GOAL = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # within reach, too short for 4 SPs
REST_GOAL = np.array([0.0, 0.0, 4 * 0.5069351, 0.0, 0.0, 0.0])

CASES = ["fig9"] + [f"uniform{k}" for k in range(N_DATASET_PAIRS)]
METHODS = ["naive", "trust"]
KEYS = [pytest.param(c, m, id=f"{c}-{m}") for c in CASES for m in METHODS]


@pytest.fixture(scope="module")
def endpoints(config):
    """case -> (start TAA, goal TAA)."""
    stacks, _ = datasets.generate(config, "uniform", 2 * N_DATASET_PAIRS, DATASET_SEED)
    out = {"fig9": (FIG9_START, FIG9_GOAL)}
    for k in range(N_DATASET_PAIRS):
        out[f"uniform{k}"] = (stacks[2 * k][0], stacks[2 * k + 1][0])
    return out


@pytest.fixture(scope="module")
def plans(config, endpoints):
    """get(case, method) -> (start, goal, PlanResult), each plan made once."""
    cache = {}

    def get(case, method):
        if (case, method) not in cache:
            start, goal = endpoints[case]
            cache[case, method] = (
                start,
                goal,
                plan(config, goal, start, PlanSettings(method=method)),
            )
        return cache[case, method]

    return get


def segment_samples(spline, n, nu):
    """(K-1, n, M) derivative ``nu`` sampled inside each segment."""
    x = spline.x
    t = x[:-1, None] + np.diff(x)[:, None] * np.linspace(0.0, 1.0 - 1e-12, n)[None, :]
    t = np.minimum(t, np.nextafter(x[1:], -np.inf)[:, None])
    return spline(t.ravel(), nu).reshape(len(x) - 1, n, -1)


# --- the Figure 9 case -----------------------------------------------------------------


def test_fig9_trust_plan_is_behaved_and_force_valid(plans):
    _, _, result = plans("fig9", "trust")
    assert result.status is PlanStatus.OK, result.reason
    assert result.method == "trust" and result.trust_iterations > 0
    m = result.planned_metrics
    assert m.valid and m.behaved and m.force_valid
    assert result.metrics.valid and result.metrics.force_valid  # along every dense waypoint too


def test_fig9_naive_is_not_behaved(plans):
    """The reason the paper needs the trust region: the direct motion overshoots the end forces."""
    _, _, result = plans("fig9", "naive")
    assert result.status is PlanStatus.OK, result.reason
    assert not result.planned_metrics.behaved
    assert (
        result.planned_metrics.max_force_mid
        > plans("fig9", "trust")[2].planned_metrics.max_force_mid
    )


# --- every plan: waypoints, endpoints, timing, metrics ---------------------------------


@pytest.mark.parametrize("case, method", KEYS)
def test_plan_ok(plans, case, method):
    _, _, result = plans(case, method)
    assert result.status is PlanStatus.OK, result.reason
    assert result.method == method
    assert result.path is not None and result.timing is not None


@pytest.mark.parametrize("case, method", KEYS)
def test_waypoints_independently_valid(config, plans, case, method):
    """Zero invalid waypoints labelled valid: numpy re-check of every waypoint."""
    _, goal, result = plans(case, method)
    reports = result.path.reports
    T_goal = taa_to_transform(goal)
    for k, r in enumerate(reports):
        last = k == len(reports) - 1
        violations = kinematic_violations(config, r.T_base_plate, T_goal if last else None)
        assert violations == [], f"waypoint {k}: {violations}"
        assert r.valid
        np.testing.assert_allclose(
            r.leg_lengths, chain_leg_lengths(config, r.T_base_plate), rtol=0, atol=LENGTH_TOL
        )
        np.testing.assert_allclose(
            r.leg_forces, leg_forces(config, r.T_base_plate), rtol=0, atol=FORCE_TOL
        )
    lengths = result.path.leg_lengths.reshape(len(reports), -1)
    assert np.max(np.abs(np.diff(lengths, axis=0))) <= WAYPOINT_SPACING + SPACING_TOL


@pytest.mark.parametrize("case, method", KEYS)
def test_path_starts_at_start_and_reaches_goal(config, plans, case, method):
    start, goal, result = plans(case, method)
    first, last = result.path.reports[0].T_base_plate, result.path.reports[-1].T_base_plate
    dp, dr = end_effector_error(first[-1], taa_to_transform(start))  # the OPT start stack
    assert dp < GOAL_TOL and dr < GOAL_TOL
    dp, dr = end_effector_error(last[-1], taa_to_transform(goal))
    assert dp < GOAL_TOL and dr < GOAL_TOL
    assert result.metrics.max_force_ends == pytest.approx(
        max(np.abs(leg_forces(config, first)).max(), np.abs(leg_forces(config, last)).max()),
        abs=FORCE_TOL,
    )


@pytest.mark.parametrize("case, method", KEYS)
def test_timing_respects_limits(config, plans, case, method):
    _, _, result = plans(case, method)
    timing = result.timing
    k = len(result.path.reports)
    assert (
        timing.times.shape == (k,) and timing.times[0] == 0.0 and np.all(np.diff(timing.times) > 0)
    )
    positions = result.path.leg_lengths.reshape(k, -1)
    spline = hermite(timing.times, positions)
    vel = np.abs(segment_samples(spline, SAMPLES_PER_SEGMENT, 1))
    acc = np.abs(segment_samples(spline, SAMPLES_PER_SEGMENT, 2))
    assert vel.max() <= config.velocity_max * (1 + LIMIT_RTOL)
    assert acc.max() <= config.acceleration_max * (1 + LIMIT_RTOL)
    np.testing.assert_allclose(
        spline(timing.times[[0, -1]], 1), 0.0, atol=1e-12
    )  # at rest at both ends
    q = segment_samples(spline, SAMPLES_PER_SEGMENT, 0)  # the legs stay in range between waypoints
    assert np.all(q >= positions.min(axis=0) - LENGTH_TOL) and np.all(
        q <= positions.max(axis=0) + LENGTH_TOL
    )
    assert (
        q.min() >= config.length_min - VALIDITY_TOL and q.max() <= config.length_max + VALIDITY_TOL
    )


@pytest.mark.parametrize("case, method", KEYS)
def test_metrics_agree_with_the_waypoints(config, plans, case, method):
    _, _, result = plans(case, method)
    peaks = [np.abs(leg_forces(config, r.T_base_plate)).max() for r in result.path.reports]
    m = result.metrics
    assert m.max_force == pytest.approx(max(peaks), abs=FORCE_TOL)
    assert m.max_force_mid == pytest.approx(max(peaks[1:-1]), abs=FORCE_TOL)
    assert m.valid and m.energy >= 0
    p = result.planned_metrics
    assert p.max_force_ends == pytest.approx(m.max_force_ends, abs=FORCE_TOL)  # same endpoints
    assert p.max_force <= m.max_force + FORCE_TOL  # the planner's poses are among the waypoints
    if method == "naive":
        assert p == m  # naive: the waypoints are the planner's poses


# --- documents -------------------------------------------------------------------------


@pytest.mark.parametrize("case, method", KEYS)
def test_joint_trajectory_arrays(config, plans, case, method):
    _, _, result = plans(case, method)
    jt = joint_trajectory(result)
    k, n = len(result.path.reports), config.num_sps
    assert jt.joint_names == [f"sp{i}_leg{j}" for i in range(n) for j in range(6)]
    assert len(jt.joint_names) == 24 and jt.joint_names == joint_names(n)
    assert jt.positions.shape == jt.velocities.shape == jt.efforts.shape == (k, 6 * n)
    lengths, forces = result.path.leg_lengths, result.path.leg_forces
    for i in range(n):
        for j in range(6):
            np.testing.assert_array_equal(jt.positions[:, 6 * i + j], lengths[:, i, j])
            np.testing.assert_array_equal(jt.efforts[:, 6 * i + j], forces[:, i, j])
    np.testing.assert_array_equal(jt.times, result.timing.times)
    np.testing.assert_array_equal(jt.velocities, result.timing.velocities)


@pytest.mark.parametrize("case, method", KEYS)
def test_trajectory_document_is_json(plans, case, method):
    start, goal, result = plans(case, method)
    doc = json.loads(json.dumps(to_trajectory_document(result, start, goal), allow_nan=False))
    assert (
        len(doc["waypoints"])
        == len(doc["times"])
        == len(doc["velocities"])
        == len(result.path.reports)
    )
    assert doc["status"] == "ok" and doc["method"] == method
    assert doc["duration"] == pytest.approx(result.timing.duration)
    assert doc["goal"] == list(goal) and doc["start"] == list(start)
    assert doc["planned_metrics"]["behaved"] == result.planned_metrics.behaved


def test_failed_plan_document_and_no_joint_trajectory(config):
    result = plan(config, SHORT_GOAL, REST_GOAL, PlanSettings(method="naive"))
    doc = json.loads(json.dumps(to_trajectory_document(result, None, SHORT_GOAL), allow_nan=False))
    assert doc["status"] == "goal_infeasible" and doc["waypoints"] == [] and doc["times"] is None
    assert doc["start"] is None and doc["metrics"] is None
    with pytest.raises(ValueError):
        joint_trajectory(result)


# --- auto ------------------------------------------------------------------------------


def test_auto_picks_naive_only_when_it_is_good(config, plans):
    expected_labels = set()
    for case in CASES:
        start, goal, naive = plans(case, "naive")
        n = naive.planned_metrics
        good = naive.status is PlanStatus.OK and n.valid and n.force_valid and n.behaved
        expected = "auto:naive" if good else "auto:trust"
        expected_labels.add(expected)
        auto = plan(config, goal, start, PlanSettings(method="auto"))
        assert auto.status is PlanStatus.OK and auto.method == expected, case
        same = plans(case, expected.split(":")[1])[2]  # auto's path is that method's path
        np.testing.assert_array_equal(auto.path.plates, same.path.plates)
    assert expected_labels == {"auto:naive", "auto:trust"}  # both branches exercised


# --- given plates ----------------------------------------------------------------------


def test_given_start_and_goal_plates_used_as_they_are(config):
    stacks, _ = datasets.generate(config, "uniform", 2, DATASET_SEED)
    (_, start_plates), (goal, goal_plates) = stacks
    result = plan(
        config, goal, start_plates, PlanSettings(method="naive"), goal_plates=goal_plates
    )
    assert result.status is PlanStatus.OK, result.reason
    np.testing.assert_array_equal(result.path.reports[0].T_base_plate, start_plates)
    np.testing.assert_array_equal(result.path.reports[-1].T_base_plate, goal_plates)


def test_given_goal_plates_must_reach_the_goal(config):
    stacks, _ = datasets.generate(config, "uniform", 2, DATASET_SEED)
    (start, _), (goal, goal_plates) = stacks
    other = np.array(goal, dtype=float)
    other[2] += 0.01  # 1 cm above where the given plates end
    result = plan(config, other, start, PlanSettings(method="naive"), goal_plates=goal_plates)
    assert result.status is PlanStatus.GOAL_INFEASIBLE
    assert "end_effector_position" in result.reason and result.path is None


# --- infeasible endpoints and bad input --------------------------------------------------


def test_start_beyond_reach(config):
    result = plan(config, REST_GOAL, FAR_START, PlanSettings(method="naive"))
    assert result.status is PlanStatus.START_INFEASIBLE
    assert result.path is None and result.timing is None and result.metrics is None


def test_start_beyond_reach_names_reach(config):
    result = plan(config, REST_GOAL, FAR_START, PlanSettings(method="naive"))
    assert "reach" in result.reason


def test_goal_beyond_reach_names_reach(config):
    result = plan(config, FAR_START, REST_GOAL, PlanSettings(method="naive"))
    assert result.status is PlanStatus.GOAL_INFEASIBLE
    assert "reach" in result.reason


def test_goal_within_reach_but_unreachable(config):
    result = plan(config, SHORT_GOAL, REST_GOAL, PlanSettings(method="trust"))
    assert result.status is PlanStatus.GOAL_INFEASIBLE
    assert "leg_length_min" in result.reason  # the constraint that cannot be met
    assert result.path is None and result.trust_iterations == 0


def test_invalid_start_plates(config):
    plates = config.rest_plates()
    plates[1, 2, 3] += 0.2  # plate 1 up 0.2 m: SP 0 too long, SP 1 too short
    result = plan(config, REST_GOAL, plates, PlanSettings(method="naive"))
    assert result.status is PlanStatus.START_INFEASIBLE
    assert "leg_length_max" in result.reason and "leg_length_min" in result.reason
    assert result.path is None


@pytest.mark.parametrize(
    "goal, start, method",
    [
        pytest.param([np.nan, 0, 2.0, 0, 0, 0], REST_GOAL, "naive", id="nan_goal"),
        pytest.param([0, 0, 2.0, 0, 0], REST_GOAL, "naive", id="short_goal_vector"),
        pytest.param(REST_GOAL, np.zeros(5), "naive", id="start_shape_5"),
        pytest.param(REST_GOAL, np.zeros((4, 4, 4)), "naive", id="start_shape_4_plates"),
        pytest.param(REST_GOAL, REST_GOAL, "rrt", id="unknown_method"),
    ],
)
def test_bad_input_raises(config, goal, start, method):
    with pytest.raises(ValueError):
        plan(config, np.asarray(goal, dtype=float), start, PlanSettings(method=method))


#: Repeated dataset (1,000 records, seed 1), records 84 -> 85: goals (TAA) whose trust-region
#: iterates no interpolation joins validly (every one breaks a joint-angle bound right after
#: the start: bench trajectories' "waypoint 1: top_angle" before bridging).
UNJOINED_PAIR = (
    [
        0.686324039741087,
        -0.8904990482255815,
        1.362277820570349,
        -1.390248794750046,
        0.588244895185415,
        -2.1678973182593757,
    ],
    [
        0.35350394449918865,
        -0.2696579955286754,
        1.7277670987807312,
        -0.08112264379376362,
        0.21773151947292396,
        -2.8525171366556177,
    ],
)


@pytest.fixture(scope="module")
def unjoined_endpoints(config):
    """OPT at both UNJOINED_PAIR goals, as bench trajectories makes its endpoints."""
    margin = PlanSettings().trust.cosine_margin
    return tuple(
        solve(
            config, PoseRequest(np.array(g), options=OptOptions(cosine_margin=margin))
        ).report.T_base_plate
        for g in UNJOINED_PAIR
    )


@pytest.mark.slow
def test_trust_iterates_no_interpolation_joins_are_bridged(config, unjoined_endpoints):
    start, goal = unjoined_endpoints
    result = plan(
        config,
        np.array(UNJOINED_PAIR[1]),
        start,
        PlanSettings(method="trust", trust=TrustRegionSettings(path_force_tol=None)),
        goal_plates=goal,
    )
    assert result.status is PlanStatus.OK, result.reason
    assert "bridging steps" in result.reason
    assert result.planned_metrics.behaved and result.planned_metrics.force_valid
    T_goal = taa_to_transform(np.array(UNJOINED_PAIR[1]))
    last = len(result.path.reports) - 1
    for k, report in enumerate(result.path.reports):
        assert (
            kinematic_violations(config, report.T_base_plate, T_goal if k == last else None) == []
        )


@pytest.mark.slow
def test_trust_plan_keeps_every_waypoint_within_the_endpoints_max(config, unjoined_endpoints):
    """The planner's default trust region: the same pair needs no bridge, and every dense
    waypoint it returns (re-checked here) is valid and within the endpoints' max force
    plus PATH_FORCE_TOL."""
    start, goal = unjoined_endpoints
    result = plan(
        config, np.array(UNJOINED_PAIR[1]), start, PlanSettings(method="trust"), goal_plates=goal
    )
    assert result.status is PlanStatus.OK, result.reason
    assert "bridging" not in result.reason
    ends = max(np.abs(leg_forces(config, p)).max() for p in (start, goal))
    T_goal = taa_to_transform(np.array(UNJOINED_PAIR[1]))
    last = len(result.path.reports) - 1
    for k, report in enumerate(result.path.reports):
        plates = report.T_base_plate
        assert kinematic_violations(config, plates, T_goal if k == last else None) == []
        assert np.abs(leg_forces(config, plates)).max() <= ends + PATH_FORCE_TOL, k
    assert result.metrics.max_force_mid <= result.metrics.max_force_ends + PATH_FORCE_TOL


def test_a_trust_plan_without_a_path_in_the_bound_says_so(config, monkeypatch):
    """No dense segment ever within the bound (injected): the unbounded path comes back,
    the plan's reason saying that no path within the bound was found."""
    monkeypatch.setattr(trust_region._Bound, "segment", lambda self, start, T_to: None)
    goal = np.array([0.05, 0.02, 1.98, 0.05, 0.02, 0.0])  # a short motion from the rest pose
    result = plan(config, goal, REST_GOAL, PlanSettings(method="trust"))
    assert result.status is PlanStatus.OK, result.reason
    assert "no path within the endpoints' max force" in result.reason


# --- obstacles: every waypoint checked by the collision library --------------------------

SWEEP_START = np.array([0.45, 0.0, 1.75, 0.0, 0.45, 0.0])  # end effector swings 0.9 m ...
SWEEP_GOAL = np.array([-0.45, 0.0, 1.75, 0.0, -0.45, 0.0])  # ... over the base
BALL_RADIUS = 0.03  # m
BALL_DEPTH = 0.01  # m below the end effector's face at the sweep's middle waypoint: in its plate


@pytest.fixture(scope="module")
def sweep(config):
    """The naive sweep without a scene, and a ball its middle waypoint's plate passes through."""
    from assembler_ros.core.scene import Obstacle
    from assembler_ros.core.transforms import make_transform

    free = plan(config, SWEEP_GOAL, SWEEP_START, PlanSettings(method="naive"))
    assert free.status is PlanStatus.OK
    mid = free.path.reports[len(free.path.reports) // 2].T_base_plate[-1][:3, 3]
    centre = mid - [0.0, 0.0, BALL_DEPTH]
    ball = Obstacle("ball", "sphere", (BALL_RADIUS,), make_transform(np.eye(3), centre))
    return free, ball


def test_a_path_through_an_obstacle_is_never_ok(config, sweep):
    from assembler_ros.core.collision import CollisionModel
    from assembler_ros.core.scene import Scene

    free, ball = sweep
    scene = Scene((ball,))
    model = CollisionModel(config)
    for end in (free.path.reports[0], free.path.reports[-1]):  # the ends clear the ball
        assert model.clearance(end.T_base_plate, scene).ok(0.0)
    hit = plan(config, SWEEP_GOAL, SWEEP_START, PlanSettings(method="naive", scene=scene))
    assert hit.status is PlanStatus.COLLISION and hit.timing is None
    assert "obstacle ball" in hit.reason and hit.reason.startswith("waypoint ")
    k = int(hit.reason.split()[1])
    assert not model.clearance(hit.path.reports[k].T_base_plate, scene).ok(0.0)
    assert all(model.clearance(r.T_base_plate, scene).ok(0.0) for r in hit.path.reports[:k])


def test_an_empty_scene_checks_self_collision_and_changes_no_free_path(config, sweep):
    from assembler_ros.core.collision import CollisionModel
    from assembler_ros.core.scene import Scene

    free, _ = sweep
    checked = plan(config, SWEEP_GOAL, SWEEP_START, PlanSettings(method="naive", scene=Scene()))
    assert checked.status is PlanStatus.OK
    np.testing.assert_array_equal(checked.path.leg_lengths, free.path.leg_lengths)
    model = CollisionModel(config)
    assert all(model.clearance(r.T_base_plate).ok(0.0) for r in checked.path.reports)


def test_a_start_within_the_clearance_is_refused_naming_the_bodies(config, sweep):
    from assembler_ros.core.scene import Scene

    _, ball = sweep
    far = 1.0  # m: more than any two bodies of the robot are apart from the ball and others
    result = plan(
        config,
        SWEEP_GOAL,
        SWEEP_START,
        PlanSettings(method="naive", scene=Scene((ball,)), clearance_min=far),
    )
    assert result.status is PlanStatus.START_INFEASIBLE
    assert result.reason.startswith("start pose collides: ")
    assert "(clearance_min 1000 mm)" in result.reason
