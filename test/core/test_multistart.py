"""Multi-start OPT and OPT over many goals (assembler_ros.core.multistart)."""

import dataclasses

import numpy as np
import pytest

from assembler_ros import batch
from assembler_ros.core import datasets, multistart
from assembler_ros.core.chain import decompose
from assembler_ros.core.kinematics import end_effector_error
from assembler_ros.core.multistart import PoseRequest, best_of, initial_stacks, perturb, solve
from assembler_ros.core.opt import OptStatus, optimise
from assembler_ros.core.same_sp import same_sp_init
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import rotation_angle, taa_to_transform

PLATE_TOL = 1e-12  # m and matrix entries: a stack reproduced by the same computation
GOAL_TOL = 1e-9  # m and rad: a same-SP stack's plate N vs the goal
NO_WORSE_TOL = 1e-6  # N: more starts may not end above one start by more than this
PARALLEL_TOL = 1e-6  # N: max force of a goal solved in a worker vs in-process
BOUND_SLACK = 1e-12  # m and rad: rounding room on the perturbation bounds
N_PERTURB = 50  # random perturbations checked
MAX_STARTS = 6  # K from 1 to this

UNROTATED_GOAL = np.array([0.05, -0.02, 2.0, 0.0, 0.0, 0.0])
ROTATED_GOAL = np.array(
    [0.1907, -0.0796, 1.8452, -0.3349, 0.7096, -1.7021]
)  # first same-SP try accepted
# A Repeated dataset goal whose first same-SP try is rejected (too tilted): the reflected try is
# chosen.
REFLECTED_GOAL = np.array([1.3107, -0.1681, 1.1154, 1.3309, -1.2141, 2.172])


def expected_names(goal, init, k, config):
    chosen = same_sp_init(config, goal)
    same = ["same"]
    if np.linalg.norm(goal[3:]) > 0:
        same.append("same_first" if chosen.reflected else "same_reflected")
    deterministic = ["sik"] + same if init == "sik" else same + ["sik"]
    names = deterministic + [f"random{i}" for i in range(k)]
    return names[:k]


def test_goal_fixtures_cover_both_same_sp_tries(config):
    assert not same_sp_init(config, ROTATED_GOAL).reflected
    assert same_sp_init(config, REFLECTED_GOAL).reflected
    assert same_sp_init(config, REFLECTED_GOAL).accepted


# --- initial stacks -------------------------------------------------------------------


@pytest.mark.parametrize("init", ["same", "sik"])
@pytest.mark.parametrize(
    "goal",
    [UNROTATED_GOAL, ROTATED_GOAL, REFLECTED_GOAL],
    ids=["unrotated", "rotated", "reflected"],
)
def test_initial_stack_names_and_order(config, goal, init):
    for k in range(1, MAX_STARTS + 1):
        stacks = initial_stacks(config, PoseRequest(goal, init=init, starts=k))
        names = [name for name, _ in stacks]
        assert names == expected_names(goal, init, k, config), f"K={k}"
        assert names[0] == init  # K = 1 gives just the init


@pytest.mark.parametrize(
    "goal",
    [UNROTATED_GOAL, ROTATED_GOAL, REFLECTED_GOAL],
    ids=["unrotated", "rotated", "reflected"],
)
def test_initial_stacks_content(config, goal):
    stacks = dict(initial_stacks(config, PoseRequest(goal, starts=MAX_STARTS)))
    T_goal = taa_to_transform(goal)
    for name, plates in stacks.items():
        assert plates.shape == (config.num_sps + 1, 4, 4)
        np.testing.assert_allclose(plates[0], np.eye(4), rtol=0, atol=PLATE_TOL)
        if name.startswith("same"):
            assert max(end_effector_error(plates[-1], T_goal)) < GOAL_TOL, name
    np.testing.assert_allclose(
        stacks["same"], same_sp_init(config, goal).T_base_plate, rtol=0, atol=PLATE_TOL
    )
    np.testing.assert_allclose(
        stacks["sik"], sik_init(config, goal).T_base_plate, rtol=0, atol=PLATE_TOL
    )
    if "same_reflected" in stacks or "same_first" in stacks:  # the other try is a different stack
        other = stacks.get("same_reflected", stacks.get("same_first"))
        assert not np.allclose(other, stacks["same"])


def test_random_starts_follow_the_seed(config):
    def randoms(seed):
        return [
            p
            for name, p in initial_stacks(config, PoseRequest(ROTATED_GOAL, starts=5, seed=seed))
            if name.startswith("random")
        ]

    a, b, c = randoms(1), randoms(1), randoms(2)
    assert len(a) == 2
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0], a[1])  # successive random starts differ
    assert not np.allclose(a[0], c[0])  # another seed, other starts


# --- perturb ------------------------------------------------------------------------------


def test_perturb_bounded_and_keeps_base(config, random_valid_stack):
    rng = np.random.default_rng(17)
    for _ in range(N_PERTURB):
        plates = random_valid_stack(rng)
        before = plates.copy()
        moved = perturb(plates, rng)
        np.testing.assert_array_equal(plates, before)  # the input is not modified
        np.testing.assert_allclose(moved[0], np.eye(4), rtol=0, atol=PLATE_TOL)
        assert not np.allclose(moved[1:], plates[1:])
        for T_old, T_new in zip(decompose(plates), decompose(moved)):
            d = np.linalg.inv(T_old) @ T_new  # the per-SP motion, in the SP's top-plate frame
            assert rotation_angle(d[:3, :3]) <= multistart.RANDOM_ROTATION + BOUND_SLACK
            assert np.max(np.abs(d[:3, 3])) <= multistart.RANDOM_TRANSLATION + BOUND_SLACK


# --- best_of ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_result(config):
    goal = ROTATED_GOAL
    return optimise(config, goal, same_sp_init(config, goal).T_base_plate, start="same")


def fake(result, name, valid, max_force):
    report = dataclasses.replace(result.report, valid=valid, max_force=max_force)
    return dataclasses.replace(result, report=report, start=name)


def test_best_of_lowest_valid(real_result):
    results = [
        fake(real_result, "a", True, 300.0),
        fake(real_result, "b", False, 10.0),
        fake(real_result, "c", True, 250.0),
        fake(real_result, "d", True, 400.0),
    ]
    assert best_of(results).start == "c"  # "b" is lower but invalid


def test_best_of_passes_over_an_unsolved_start(real_result):
    unsolved = dataclasses.replace(
        fake(real_result, "a", True, 10.0), status=OptStatus.SOLVER_FAILURE
    )  # its start stack is valid and low, but no solver answer
    assert best_of([unsolved, fake(real_result, "b", True, 300.0)]).start == "b"


def test_best_of_falls_back_to_first(real_result):
    results = [fake(real_result, "a", False, 300.0), fake(real_result, "b", False, 10.0)]
    assert best_of(results).start == "a"


def test_best_of_single(real_result):
    assert best_of([real_result]) is real_result


# --- solve -----------------------------------------------------------------------------------


@pytest.mark.parametrize("goal", [ROTATED_GOAL, REFLECTED_GOAL], ids=["rotated", "reflected"])
def test_more_starts_no_worse(config, goal):
    one = solve(config, PoseRequest(goal, starts=1))
    three = solve(config, PoseRequest(goal, starts=3))
    assert one.report.valid and three.report.valid
    assert one.start == "same"
    assert three.start in expected_names(goal, "same", 3, config)
    assert three.max_force <= one.max_force + NO_WORSE_TOL
    assert three.iterations >= one.iterations  # the total over all starts
    # starts=1 is OPT from the same-SP stack.
    direct = optimise(config, goal, same_sp_init(config, goal).T_base_plate, start="same")
    assert one.max_force == pytest.approx(direct.max_force, abs=PARALLEL_TOL)


def test_solve_in_parallel_processes_matches_serial(config):
    goals = [g for g, _ in datasets.generate(config, "extreme", 4, seed=0)[0]]
    assert len({tuple(g) for g in goals}) == 4  # four different goals, so order is checkable
    requests = [PoseRequest(g) for g in goals]
    serial = [solve(config, r) for r in requests]
    with batch.connect(batch.parse_scheduler(None, 2)) as cluster:  # the one seam for many goals
        parallel = batch.run_ordered(cluster, solve, config, requests)
    assert len(parallel) == len(serial) == len(goals)
    for goal, s, p in zip(goals, serial, parallel):
        assert p.status == s.status
        assert p.max_force == pytest.approx(s.max_force, abs=PARALLEL_TOL)
        # Order preserved: each answer ends at its own goal.
        assert (
            max(end_effector_error(p.report.T_base_plate[-1], taa_to_transform(goal))) < GOAL_TOL
        )
