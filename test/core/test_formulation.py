"""What the OPT formulations share (assembler_ros.core.formulation): the refinement
scheme of 3.4.4, driven by a fake solver, and the start-stack statics."""

import numpy as np
import pytest

from assembler_ros.core.formulation import OptOptions, Step, initial_forces, refine
from assembler_ros.core.statics import leg_forces

# --- refinement scheme (3.4.4) with a fake solver ----------------------------------------


class FakeSolver:
    """solve_once stand-in: returns scripted statuses and records what it was given."""

    def __init__(self, statuses, iterations=None):
        self.statuses = list(statuses)
        self.iterations = iterations  # None: use all of max_iter
        self.calls = []  # (plates passed in, max_iter)

    def __call__(self, plates, max_iter):
        status = self.statuses[min(len(self.calls), len(self.statuses) - 1)]
        self.calls.append((plates, max_iter))
        its = max_iter if self.iterations is None else min(self.iterations, max_iter)
        out = np.array(plates, copy=True)
        out[1, 0, 3] += 1.0  # every run moves the plates, so we can tell them apart
        return Step(out, np.zeros((4, 6)), status, its)


def initial_plates(config):
    return config.rest_plates()


def test_fake_solver_moves_plates(config):
    """Guard for the checks below: a fake run's plates differ from its input."""
    step = FakeSolver(["Solve_Succeeded"])(initial_plates(config), 10)
    assert not np.array_equal(step.plates, initial_plates(config))


def test_refine_max_iterations_then_success(config):
    fake = FakeSolver(["Maximum_Iterations_Exceeded", "Solve_Succeeded"], iterations=None)
    options = OptOptions()
    step, used, converged = refine(fake, initial_plates(config), options)
    assert converged
    assert len(fake.calls) == 2
    assert step.status == "Solve_Succeeded"
    assert used == sum(k for _, k in fake.calls)
    # The second run starts where the first stopped.
    assert fake.calls[1][0][1, 0, 3] == pytest.approx(initial_plates(config)[1, 0, 3] + 1.0)


def test_refine_two_infeasible_in_a_row_stop(config):
    fake = FakeSolver(["Infeasible_Problem_Detected"], iterations=40)
    step, used, converged = refine(fake, initial_plates(config), OptOptions())
    assert not converged
    assert len(fake.calls) == 2
    assert step.status == "Infeasible_Problem_Detected"
    assert used == 80


def test_refine_infeasible_streak_broken_by_progress(config):
    """Infeasible, max-iter, infeasible: not two in a row, so the solve goes on."""
    fake = FakeSolver(
        [
            "Infeasible_Problem_Detected",
            "Maximum_Iterations_Exceeded",
            "Infeasible_Problem_Detected",
            "Solve_Succeeded",
        ],
        iterations=30,
    )
    _, _, converged = refine(fake, initial_plates(config), OptOptions())
    assert converged
    assert len(fake.calls) == 4


def test_refine_errors_halve_k_and_give_up(config):
    options = OptOptions()
    fake = FakeSolver(
        ["Maximum_Iterations_Exceeded"] + ["Restoration_Failed"] * 20, iterations=None
    )
    plates = initial_plates(config)
    step, used, converged = refine(fake, plates, options)
    assert not converged
    budgets = [k for _, k in fake.calls]
    assert budgets[0] == options.refine_every
    # After the max-iter run, each error halves k: one first failure plus max_retries retries.
    errors = budgets[1:]
    assert len(errors) == options.max_retries + 1
    assert errors == [options.refine_every // 2**i for i in range(len(errors))]
    # Every retry starts from the last good plates (the max-iter run's), which are returned.
    good = fake.calls[1][0]
    for p, _ in fake.calls[1:]:
        np.testing.assert_array_equal(p, good)
    np.testing.assert_array_equal(step.plates, good)
    assert step.status == "Restoration_Failed"
    assert used <= options.max_iterations


def test_refine_last_run_gets_the_remaining_budget(config):
    options = OptOptions(max_iterations=700, refine_every=500)
    fake = FakeSolver(["Maximum_Iterations_Exceeded"], iterations=None)
    step, used, converged = refine(fake, initial_plates(config), options)
    assert not converged
    assert [k for _, k in fake.calls] == [500, 200]
    assert used == options.max_iterations
    assert step.status == "Maximum_Iterations_Exceeded"


def test_refine_error_first_returns_initial_plates(config):
    fake = FakeSolver(["Restoration_Failed"], iterations=3)
    plates = initial_plates(config)
    step, _, converged = refine(fake, plates, OptOptions())
    assert not converged
    np.testing.assert_array_equal(step.plates, plates)
    assert step.forces is None  # no run gave usable forces


STATUSES = [
    "Maximum_Iterations_Exceeded",
    "Infeasible_Problem_Detected",
    "Restoration_Failed",
    "Error_In_Step_Computation",
    "Solve_Succeeded",
]
N_SCRIPTS = 200  # random status scripts
SCRIPT_WEIGHTS = [0.6, 0.1, 0.15, 0.1, 0.05]


def test_refine_total_never_exceeds_budget(config):
    """Random scripts of statuses and iteration counts (max-iter runs use all of max_iter)."""
    rng = np.random.default_rng(7)
    plates = initial_plates(config)
    for _ in range(N_SCRIPTS):
        options = OptOptions(
            max_iterations=int(rng.integers(1, 3000)), refine_every=int(rng.integers(1, 700))
        )
        script = list(rng.choice(STATUSES, size=50, p=SCRIPT_WEIGHTS))
        budgets, reported = [], []

        def solve_once(p, max_iter, *, script=script, budgets=budgets, reported=reported):
            status = script[len(budgets) % len(script)]
            budgets.append(max_iter)
            its = (
                max_iter
                if status == "Maximum_Iterations_Exceeded"
                else int(rng.integers(0, max_iter + 1))
            )
            reported.append(its)
            return Step(p, None, status, its)

        _, used, _ = refine(solve_once, plates, options)
        assert 1 <= max(budgets) <= options.refine_every
        assert used == sum(reported)
        assert used <= options.max_iterations


def test_initial_forces_are_the_statics_of_the_start(config):
    plates = config.rest_plates()
    np.testing.assert_array_equal(initial_forces(config, plates), leg_forces(config, plates))


def test_initial_forces_of_a_singular_start_are_finite(config):
    plates = config.rest_plates()
    plates[1, :3, 3] = plates[0, :3, 3]  # top plate on the bottom one: the legs have no length
    f = initial_forces(config, plates)
    assert f.shape == (config.num_sps, 6) and np.all(np.isfinite(f))
