"""Trust-region trajectory planning (assembler_ros.core.trust_region), Section 4.2.

The Figure 9 case (one bent-over pose to the opposite one) is run once per settings
(the planner's, the paper's Figure 9 ones, and the paper's Algorithm 1 without the
dense-path force bound) and its iterates re-checked with the numpy core: the trust
region (T1), validity with the cosine margin, the convergence rule (26) and behaved
forces; with the bound, every dense waypoint too.
"""

import dataclasses
import math

import numpy as np
import pytest

from assembler_ros.core import trust_region
from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.kinematics import chain_leg_lengths, kinematic_violations, sp_margins
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.same_sp import BENT_OVER_GOAL
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.trajectory import WAYPOINT_SPACING, plate_distance
from assembler_ros.core.transforms import inverse, rotvec_to_matrix, taa_to_transform
from assembler_ros.core.trust_region import (
    PATH_FORCE_TOL,
    TrustRegionSettings,
    angle_of_frobenius,
    bridge,
    frobenius_of_angle,
    sp_frame_distance,
    step_model,
    trust_region_path,
)

FROBENIUS_TOL = 1e-12  # dimensionless: closed form vs numpy norm, float rounding
TRUST_TOL = 1e-6  # m and Frobenius: a step may exceed the trust region by the solver tolerance
COSINE_TOL = 1e-7  # cosine: iterates keep the margin up to the solver's constraint tolerance
BEHAVED_TOL = 1e-6  # N: mid-path max force may equal the endpoint max force to within this
DISTANCE_TOL = 1e-20  # m^2 / Frobenius^2: sp_frame_distance of a stack to itself is rounding only
N_ROTATIONS = 20
COSINE_CONSTRAINTS = (
    "bottom_angle",
    "top_angle",
    "plate_rotation_x",
    "plate_rotation_y",
    "plate_rotation_z",
)

FIG9_GOAL = np.array(BENT_OVER_GOAL)
FIG9_START = FIG9_GOAL * [-1, -1, 1, 1, 1, 1]  # the opposite bent-over pose
#: The planner's (the paper's Table 3) settings, the paper's Figure 9 ones, and the
#: paper's Algorithm 1 as it stands (no bound on the dense path).
SETTINGS = {
    "table3": TrustRegionSettings(),
    "figure9": TrustRegionSettings(
        eps_pos=0.2, eps_rot=math.pi / 3, lambda_force=0.04, lambda_avg=0.05
    ),
    "table3_unbounded": TrustRegionSettings(path_force_tol=None),
}
LEG_STEP_TOL = 1e-9  # m: consecutive dense waypoints are at most the spacing apart in leg length


NEARBY_SP_POSE = [0.02, -0.01, 0.47, 0.1, 0.05, 0.0]  # TAA in the SP frame, near the rest pose
WARM_SAME_POSE = 1e-6  # m: warm and cold solutions of one step problem agree to this
WARM_SAME_FORCE = 1e-3  # N


def max_force(config, plates):
    return float(np.max(np.abs(leg_forces(config, plates))))


def goal_rel(plates):
    return [inverse(a) @ b for a, b in zip(plates[:-1], plates[1:])]


def min_cosine_margin(config, plates):
    return min(
        float(np.min(sp_margins(config.sp(i), T)[name]))
        for i, T in enumerate(decompose(plates))
        for name in COSINE_CONSTRAINTS
    )


# --- helpers of the method -----------------------------------------------------------


def test_frobenius_of_angle_is_the_distance_from_identity():
    rng = np.random.default_rng(60)
    angles = np.concatenate([[0.0, np.pi], rng.uniform(0.0, np.pi, N_ROTATIONS)])
    for a in angles:
        axis = rng.normal(size=3)
        R = rotvec_to_matrix(axis / np.linalg.norm(axis) * a)
        assert frobenius_of_angle(a) == pytest.approx(
            np.linalg.norm(R - np.eye(3)), abs=FROBENIUS_TOL
        )
    assert frobenius_of_angle(math.pi / 6) == pytest.approx(
        2 * math.sqrt(2) * math.sin(math.pi / 12)
    )


def test_sp_frame_distance(config, random_valid_stack):
    rng = np.random.default_rng(61)
    goal = random_valid_stack(rng)
    rel = goal_rel(goal)
    e_pos, e_rot = sp_frame_distance(goal, rel)
    assert e_pos <= DISTANCE_TOL and e_rot <= DISTANCE_TOL
    for _ in range(3):
        e_pos, e_rot = sp_frame_distance(random_valid_stack(rng), rel)
        assert e_pos > 0 and e_rot > 0
    # One SP translated by d in its own frame: E_pos = d^2, E_rot unchanged (0).
    moved = decompose(goal)
    moved[0][:3, 3] += [0.003, -0.004, 0.0]
    e_pos, e_rot = sp_frame_distance(compose(moved), rel)
    assert e_pos == pytest.approx(0.005**2, rel=1e-9) and e_rot <= DISTANCE_TOL
    # One SP's top plate turned by a about its own origin: E_rot = ||R - I||_F^2, E_pos 0.
    turned = decompose(goal)
    turned[2] = turned[2] @ taa_to_transform([0, 0, 0, 0.1, -0.2, 0.05])
    e_pos, e_rot = sp_frame_distance(compose(turned), rel)
    angle = float(np.linalg.norm([0.1, -0.2, 0.05]))
    assert e_pos <= 1e-18 and e_rot == pytest.approx(frobenius_of_angle(angle) ** 2, rel=1e-9)


# --- the Figure 9 case ---------------------------------------------------------------


@pytest.fixture(scope="module")
def fig9_endpoints(config):
    """OPT at both bent-over poses with the trust region's cosine margin (as the planner does)."""
    margin = TrustRegionSettings().cosine_margin
    out = []
    for goal in (FIG9_START, FIG9_GOAL):
        result = solve(config, PoseRequest(goal, options=OptOptions(cosine_margin=margin)))
        assert result.report.valid
        out.append(result.report.T_base_plate)
    return tuple(out)


@pytest.fixture(scope="module", params=sorted(SETTINGS))
def fig9(request, config, fig9_endpoints):
    settings = SETTINGS[request.param]
    T_start, T_goal = fig9_endpoints
    return settings, T_start, T_goal, trust_region_path(config, T_start, T_goal, settings)


def test_fig9_converges_from_start_to_goal(fig9):
    settings, T_start, T_goal, tr = fig9
    assert tr.converged, tr.reason
    assert len(tr.poses) >= 3  # the two bent-over poses are far more than one step apart
    assert tr.iterations >= len(tr.poses) - 2
    np.testing.assert_array_equal(tr.poses[0], T_start)
    np.testing.assert_array_equal(tr.poses[-1], T_goal)


def test_fig9_iterates_respect_the_trust_region(fig9):
    settings, _, _, tr = fig9
    eps_rot_f = frobenius_of_angle(settings.eps_rot)
    for k, (prev, cur) in enumerate(zip(tr.poses[:-1], tr.poses[1:])):
        dp = np.linalg.norm(cur[1:, :3, 3] - prev[1:, :3, 3], axis=1)  # every plate above the base
        dr = np.linalg.norm(cur[1:, :3, :3] - prev[1:, :3, :3], axis=(1, 2))
        assert np.all(dp <= settings.eps_pos + TRUST_TOL), f"step {k}: moved {dp.max()} m"
        assert np.all(dr <= eps_rot_f + TRUST_TOL), f"step {k}: turned {dr.max()} (Frobenius)"


def test_fig9_stops_at_the_first_iterate_within_reach_of_the_goal(fig9):
    """(26): the goal is appended from the first iterate within eps of it, not later."""
    settings, _, T_goal, tr = fig9
    eps_rot_f = frobenius_of_angle(settings.eps_rot)
    within = [
        dp <= settings.eps_pos and dr <= eps_rot_f
        for dp, dr in (plate_distance(p, T_goal) for p in tr.poses[:-1])
    ]
    assert within[-1] and not any(within[:-1])


def test_fig9_iterates_valid_with_the_cosine_margin(config, fig9):
    settings, _, T_goal, tr = fig9
    for k, plates in enumerate(tr.poses):
        assert kinematic_violations(config, plates) == [], f"iterate {k}"
        assert min_cosine_margin(config, plates) >= settings.cosine_margin - COSINE_TOL, (
            f"iterate {k}"
        )
    assert kinematic_violations(config, tr.poses[-1], T_goal[-1]) == []


def test_fig9_behaved(config, fig9):
    _, T_start, T_goal, tr = fig9
    ends = max(max_force(config, T_start), max_force(config, T_goal))
    mid = max(max_force(config, p) for p in tr.poses[1:-1])
    assert mid <= ends + BEHAVED_TOL
    assert tr.mid_force == pytest.approx(mid, abs=1e-9)
    assert ends <= config.force_max  # so behaved is also force-valid


def test_fig9_dense_path_within_the_endpoints_max_plus_the_tolerance(config, fig9):
    settings, T_start, T_goal, tr = fig9
    if settings.path_force_tol is None:
        assert tr.segments is None
        return
    ends = max(max_force(config, T_start), max_force(config, T_goal))
    assert tr.segments is not None and len(tr.segments) == len(tr.poses) - 1
    previous = T_start
    for k, (seg, pose) in enumerate(zip(tr.segments, tr.poses[1:])):
        np.testing.assert_array_equal(seg.reports[-1].T_base_plate, pose)  # ends on its iterate
        for report in seg.reports:
            assert report.valid, f"segment {k}"
            assert max_force(config, report.T_base_plate) <= ends + settings.path_force_tol
            step = np.abs(
                chain_leg_lengths(config, report.T_base_plate)
                - chain_leg_lengths(config, previous)
            )
            assert step.max() <= WAYPOINT_SPACING + LEG_STEP_TOL, f"segment {k}"
            previous = report.T_base_plate


def test_fig9_bounded_iterates_are_held_below_the_ends_by_the_headroom(config, fig9):
    """No iterate above the endpoints' max; once one is the headroom below it, every later
    one is too."""
    settings, T_start, T_goal, tr = fig9
    if settings.path_force_tol is None:
        return
    ends = max(max_force(config, T_start), max_force(config, T_goal))
    low = ends - settings.step_headroom
    below = False
    for k, plates in enumerate(tr.poses[1:-1], start=1):
        f = max_force(config, plates)
        assert f <= (low if below else ends) + BEHAVED_TOL, k
        below = below or f <= low
    assert below  # the Figure 9 motion does get down into the band


def test_no_path_within_the_bound_falls_back_to_the_unbounded_path(config, monkeypatch):
    """No dense segment ever within the bound (injected): the bounded run fails, and the
    paper's Algorithm 1 path is returned with the reason (unchecked: no segments)."""
    T_start = config.rest_plates()
    T_goal = compose(np.repeat(taa_to_transform(NEARBY_SP_POSE)[None], config.num_sps, 0))
    assert kinematic_violations(config, T_goal) == []
    settings = TrustRegionSettings()
    monkeypatch.setattr(trust_region._Bound, "segment", lambda self, start, T_to: None)
    tr = trust_region_path(config, T_start, T_goal, settings)
    assert tr.converged, tr.reason
    assert tr.reason.startswith(f"no path within the endpoints' max force + {PATH_FORCE_TOL:g} N")
    assert tr.segments is None
    alone = trust_region_path(
        config, T_start, T_goal, dataclasses.replace(settings, path_force_tol=None)
    )
    assert len(tr.poses) == len(alone.poses) >= 3
    for mine, theirs in zip(tr.poses, alone.poses):
        np.testing.assert_allclose(mine, theirs, atol=WARM_SAME_POSE)


# --- steps and trivial paths -----------------------------------------------------------


def test_step_toward_itself_stagnates(config, random_valid_stack):
    """A step whose goal is its own pose has nothing to gain: it moves less than (27)'s
    stagnation thresholds. lambda_avg = 0: the average-force term alone may move a pose
    to lower mean forces (4.2.4), which is not stagnation."""
    settings = TrustRegionSettings(lambda_avg=0.0)
    model = step_model(config)
    rng = np.random.default_rng(62)
    for init in [config.rest_plates()] + [random_valid_stack(rng) for _ in range(3)]:
        plates, tau_max, ok, _ = model.step(
            init, goal_rel(init), settings.lambda_force, 0.0, max_force(config, init), settings
        )
        assert ok
        moved_p, moved_r = plate_distance(plates, init)
        assert moved_p <= settings.eps_pos / 100
        assert moved_r <= frobenius_of_angle(settings.eps_rot) / 100
        assert tau_max <= max_force(config, init) + BEHAVED_TOL
        assert kinematic_violations(config, plates) == []


def test_a_warm_started_step_finds_the_cold_steps_answer(config):
    """Started from a step's own multipliers, the same step problem returns the same pose
    (to WARM_SAME_POSE m) and max force (to WARM_SAME_FORCE N) as when solved cold."""
    settings = TrustRegionSettings()
    model = step_model(config)
    init = config.rest_plates()
    goal = compose(np.repeat(taa_to_transform(NEARBY_SP_POSE)[None], 4, 0))
    args = (init, decompose(goal), settings.lambda_force, settings.lambda_avg)
    f_ends = max(max_force(config, init), max_force(config, goal))
    cold, tau_cold, ok, found = model.step(*args, f_ends, settings)
    assert ok
    warm, tau_warm, ok, _ = model.step(*args, f_ends, settings, found)
    assert ok
    assert plate_distance(warm, cold)[0] <= WARM_SAME_POSE
    assert abs(tau_warm - tau_cold) <= WARM_SAME_FORCE


def test_start_at_goal_converges_at_once(config, random_valid_stack):
    T = random_valid_stack(np.random.default_rng(63))
    tr = trust_region_path(config, T, T.copy())
    assert tr.converged and tr.iterations == 0
    assert len(tr.poses) == 2
    np.testing.assert_array_equal(tr.poses[0], T)
    np.testing.assert_array_equal(tr.poses[1], T)


def test_angle_of_frobenius_inverts_frobenius_of_angle():
    for angle in np.linspace(0.0, math.pi, 13):
        assert angle_of_frobenius(frobenius_of_angle(angle)) == pytest.approx(angle, abs=1e-12)


def test_bridge_lands_valid_and_about_half_way(config, fig9_endpoints):
    # two stacks far apart: the bridge is a valid stack within half their distance of the first
    T_start, T_goal = fig9_endpoints
    f_ends = max(max_force(config, T_start), max_force(config, T_goal))
    mid = bridge(config, T_start, T_goal, f_ends)
    assert mid is not None and kinematic_violations(config, mid) == []
    assert min_cosine_margin(config, mid) >= TrustRegionSettings().cosine_margin - COSINE_TOL
    dp, dr = plate_distance(T_start, T_goal)
    moved_p, moved_r = plate_distance(mid, T_start)
    assert (
        moved_p <= dp / 2 + TRUST_TOL
        and moved_r <= frobenius_of_angle(angle_of_frobenius(dr / 2)) + TRUST_TOL
    )
    e_start, e_mid = (
        sp_frame_distance(T_start, goal_rel(T_goal)),
        sp_frame_distance(mid, goal_rel(T_goal)),
    )
    assert e_mid[0] < e_start[0] and e_mid[1] < e_start[1]  # nearer the goal than the start was
