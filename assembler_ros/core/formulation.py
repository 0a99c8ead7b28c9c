"""What every OPT formulation shares: force scaling, options, one IPOPT run, and the
iterative-refinement scheme of Section 3.4.4 around it.

A formulation (the reduced model in :mod:`opt`, the paper-literal one in
:mod:`opt_literal`) is a :class:`Model`: it builds IPOPT solvers and maps a stack of plates
to a start vector and a solution vector back to plates. :func:`step_solver` turns one into
the ``solve_once(plates, max_iter) -> Step`` that :func:`refine` drives.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import numpy as np

from assembler_ros.core._casadi import ca
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.statics import leg_forces

FORCE_SCALE = 100.0  # N per solver unit: forces enter IPOPT as O(1) numbers


@dataclasses.dataclass(frozen=True)
class OptOptions:
    """Solver settings (defaults from the paper, 3.4.4)."""

    enforce_force_max: bool = False  # M18: t <= f_max as a constraint
    # kept clear of the leg-angle and plate-rotation bounds (trajectories use a little)
    cosine_margin: float = 0.0
    max_iterations: int = 2500
    refine_every: int = 500  # k
    max_retries: int = 5
    locks: LegLocks = LegLocks()  # legs held at their lengths (equalities)


@dataclasses.dataclass(frozen=True)
class Step:
    """One IPOPT run: the plates it ended at, its leg forces (N, 6) in N (None when the
    iterate is unusable), its return status and iteration count."""

    plates: np.ndarray
    forces: np.ndarray | None
    status: str
    iterations: int


SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
INFEASIBLE = {"Infeasible_Problem_Detected"}
CONTINUE = {"Maximum_Iterations_Exceeded"}


def initial_forces(config: AssemblerConfig, plates: np.ndarray) -> np.ndarray:
    """(N, 6) N: the statics of a start stack, 0 where singular (a start, not an answer)."""
    try:
        f = leg_forces(config, plates)
    except np.linalg.LinAlgError:
        return np.zeros((config.num_sps, 6))
    return np.where(np.isfinite(f), f, 0.0)


def force_bounds(
    config: AssemblerConfig, nx: int, options: OptOptions
) -> tuple[np.ndarray, np.ndarray]:
    """(lbx, ubx) of a formulation whose last variable is the epigraph t (scaled): t >= 0,
    and t <= f_max under M18."""
    lbx, ubx = np.full(nx, -np.inf), np.full(nx, np.inf)
    lbx[-1] = 0.0
    if options.enforce_force_max:
        ubx[-1] = config.force_max / FORCE_SCALE
    return lbx, ubx


class Model(Protocol):
    """One formulation's NLP for one Assembler."""

    def solver(self, max_iter: int) -> ca.Function: ...

    def gbounds(self, options: OptOptions) -> tuple[np.ndarray, np.ndarray]:
        """(lbg, ubg) of the constraint rows under ``options`` (margins, locks)."""
        ...

    def bounds(self, options: OptOptions) -> tuple[np.ndarray, np.ndarray]: ...

    def start(
        self, plates: np.ndarray, T_goal: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, Callable]:
        """(x0, parameters, x -> plates) for a run from ``plates``."""
        ...

    def forces(self, x: np.ndarray) -> np.ndarray: ...


def step_solver(
    model: Model, T_goal: np.ndarray, options: OptOptions
) -> Callable[[np.ndarray, int], Step]:
    """solve_once(plates, max_iter) for :func:`refine`: one IPOPT run of ``model``."""
    model.solver(
        min(options.refine_every, options.max_iterations)
    )  # build before the clock starts
    lbx, ubx = model.bounds(options)
    lbg, ubg = model.gbounds(options)

    def solve_once(plates: np.ndarray, max_iter: int) -> Step:
        x0, params, plates_of = model.start(plates, T_goal)
        solver = model.solver(max_iter)
        sol = solver(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        status, its = stats.get("return_status", "Unknown"), int(stats.get("iter_count", 0))
        if not np.all(np.isfinite(x)):
            return Step(plates, None, status, its)
        return Step(plates_of(x), model.forces(x), status, its)

    return solve_once


def refine(
    solve_once: Callable[[np.ndarray, int], Step], plates: np.ndarray, options: OptOptions
) -> tuple[Step, int, bool]:
    """The iterative-refinement scheme of 3.4.4 around one formulation.

    Args:
        solve_once: (plates, max_iter) -> Step; it must re-initialise every auxiliary
            quantity from the plates it is given (and put the end effector at the goal).
    Returns:
        (last usable step, iterations used, converged). A step without forces is no
        solver answer: its plates are the stack the last run started from (``plates``
        itself, status "Not_Started", when no run was made).
    """
    remaining, k, retries, infeasible_streak, used = (
        options.max_iterations,
        options.refine_every,
        0,
        0,
        0,
    )
    last = Step(plates, None, "Not_Started", 0)
    while remaining > 0:
        step = solve_once(last.plates, min(k, remaining))
        used += step.iterations
        if step.status in SUCCESS:
            return step, used, True
        if step.status in CONTINUE:
            last, remaining, infeasible_streak = step, remaining - step.iterations, 0
        elif step.status in INFEASIBLE:
            infeasible_streak += 1
            if infeasible_streak == 2:
                return step, used, False
            last, remaining = step, remaining - k
        else:  # solver error: halve k, retry from the last good plates
            retries += 1
            if retries > options.max_retries:
                return dataclasses.replace(last, status=step.status), used, False
            remaining -= step.iterations
            k = max(1, k // 2)
    return last, used, False
