"""Force-optimal pose optimisation, OPT (Section 3.4, with NOTES.md statics).

For a goal end-effector pose, choose the interior plate poses minimising the largest
|leg force| subject to every kinematic validity constraint, with the base fixed and
plate N exactly at the goal (M13), solved by IPOPT through CasADi.

Two formulations of the same problem (``formulation=``):

- ``"reduced"`` (default): the driving variables only, the interior plate poses, each
  as a position and a Gibbs vector w relative to an anchor rotation (R = R_anchor
  cayley(w): no orthonormality constraints), plus the leg forces as variables tied by
  the equilibrium equalities Jt tau = -W and the epigraph variable t >= |tau|. Plate 0
  and plate N are constants, so the end effector is at the goal by construction.
- ``"literal"``: the paper's QCQP as it stands (:mod:`opt_literal`), every auxiliary
  quantity a variable with its defining equality.

Robustness (3.4.4): IPOPT runs at most k iterations at a time (k = 500, halved on each
solver error, up to 5 retries, 2,500 iterations in all); between runs the model is
re-initialised from the current plates (re-anchored rotations, end effector reset). A
first "locally infeasible" answer costs k iterations and re-initialises; a second one in
a row ends the solve as infeasible. Every result is re-checked with the numpy core and
reports what the numpy core says.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import time

import numpy as np

from assembler_ros.core import symbolic
from assembler_ros.core._casadi import ca
from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.formulation import (
    FORCE_SCALE,
    INFEASIBLE,
    OptOptions,
    force_bounds,
    initial_forces,
    refine,
    step_solver,
)
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.methods import Formulation
from assembler_ros.core.opt_literal import literal_model
from assembler_ros.core.pose_document import to_document
from assembler_ros.core.transforms import cayley, make_transform, taa_to_transform

MODELS_KEPT = 16  # robot descriptions whose models stay built: a ROM's payload sweep uses one each


class OptStatus(str, enum.Enum):
    OPTIMAL = "optimal"  # valid and max |force| <= f_max
    OVER_FORCE_MAX = "valid_over_force_max"  # valid, but the best found exceeds f_max
    INFEASIBLE = "infeasible"  # no valid pose found from this start: the goal may be unreachable
    # IPOPT kept failing (the pose is not valid), or never reached a usable point (the pose
    # is the unsolved start, valid or not: binding says "unsolved: ...")
    SOLVER_FAILURE = "solver_failure"


@dataclasses.dataclass(frozen=True)
class OptResult:
    """An OPT answer, as the numpy core sees it.

    report: the numpy evaluation of the returned plates against the goal.
    iterations: IPOPT iterations over all runs; solve_time: s, wall clock.
    start: which initial stack this came from (e.g. "same", "sik").
    solver_status: IPOPT's last return status ("Not_Started" when no run was made).
    binding: for an infeasible goal, the constraints violated at the best point found (or
    why it was rejected up front); for an unsolved start, why ("unsolved: ...").
    force_gap: N, max |solver's leg force - numpy statics| at the answer (NaN if unsolved).
    """

    status: OptStatus
    report: PoseReport
    iterations: int
    solve_time: float
    start: str
    solver_status: str
    binding: tuple[str, ...] = ()
    force_gap: float = float("nan")

    @property
    def max_force(self) -> float:
        return self.report.max_force

    def to_document(self, goal_taa: np.ndarray) -> dict:
        """The OPT result document (msg_docs/opt_result.md)."""
        return {
            "goal": np.asarray(goal_taa, dtype=float).tolist(),
            "status": self.status.value,
            "start": self.start,
            "iterations": self.iterations,
            "solve_time": self.solve_time,
            "solver_status": self.solver_status,
            "binding": list(self.binding),
            "force_gap": self.force_gap if np.isfinite(self.force_gap) else None,
            "pose": to_document(self.report),
        }


def reach_bound(config: AssemblerConfig) -> float:
    """m: no SP can move its top plate origin further than this from its bottom origin.

    p = b_j + L_j - R a_j for every leg j, so |p| <= min_j (|b_j| + |a_j|) + L_max.
    """
    return max(
        float(
            np.min(
                np.linalg.norm(sp.joints_bottom, axis=1) + np.linalg.norm(sp.joints_top, axis=1)
            )
        )
        + sp.length_max
        for sp in config.sps
    )


class ReducedModel:
    """The reduced OPT NLP of one Assembler, built once; IPOPT solvers cached per k."""

    def __init__(self, config: AssemblerConfig):
        self.config = config
        n = config.num_sps
        self.n_interior = n - 1
        w = ca.SX.sym("w", 6 * self.n_interior)  # per interior plate: p (3), Gibbs w (3)
        tau = ca.SX.sym("tau", 6 * n)  # leg forces / FORCE_SCALE
        t = ca.SX.sym("t")  # max |force| / FORCE_SCALE
        goal_R = ca.SX.sym("goal_R", 3, 3)
        goal_p = ca.SX.sym("goal_p", 3)
        anchors = [ca.SX.sym(f"anchor{k}", 3, 3) for k in range(1, n)]
        payload_mass = ca.SX.sym("payload_mass")
        payload_point = ca.SX.sym("payload_point", 3)
        plates: list[symbolic.Pose] = [(ca.SX.eye(3), ca.SX.zeros(3, 1))]
        for k in range(self.n_interior):
            p, g = w[6 * k : 6 * k + 3], w[6 * k + 3 : 6 * k + 6]
            plates.append((anchors[k] @ symbolic.cayley(g), p))
        plates.append((goal_R, goal_p))
        self.rows = symbolic.validity_rows(config, plates)
        balance = symbolic.equilibrium_rows(
            config, plates, tau, FORCE_SCALE, payload_mass, payload_point
        )
        g = ca.vertcat(self.rows.g, balance, t - tau, t + tau)
        x = ca.vertcat(w, tau, t)
        params = ca.vertcat(
            ca.vec(goal_R), goal_p, *[ca.vec(a) for a in anchors], payload_mass, payload_point
        )
        self.nlp = {"x": x, "p": params, "f": t, "g": g}
        self._tail = (
            np.zeros(18 * n),  # equilibrium (= 0), then t -+ tau >= 0
            np.concatenate([np.zeros(6 * n), np.full(12 * n, np.inf)]),
        )
        self.nx = int(x.numel())

    @functools.lru_cache(maxsize=8)  # noqa: B019  # kept with the model, which lives on purpose
    def solver(self, max_iter: int) -> ca.Function:
        # plain MUMPS: 0.88x OPT time (p50), the same iterations and optimum on 300 of 300
        # dataset goals (bench/experiments/opt_speed.py)
        return symbolic.ipopt("opt_reduced", self.nlp, max_iter, plain_mumps=True)

    def gbounds(self, options: OptOptions) -> tuple[np.ndarray, np.ndarray]:
        lb, ub = self.rows.bounds(options.cosine_margin, options.locks)
        return np.concatenate([lb, self._tail[0]]), np.concatenate([ub, self._tail[1]])

    # numpy <-> solver vector
    def pack(self, plates: np.ndarray, forces: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """(x0, anchors) for a stack: interior plates anchored at themselves (w = 0)."""
        body = []
        for k in range(1, self.config.num_sps):
            body += [plates[k][:3, 3], np.zeros(3)]
        tau = forces.ravel() / FORCE_SCALE
        x0 = np.concatenate([*body, tau, [np.max(np.abs(tau))]])
        return x0, [plates[k][:3, :3] for k in range(1, self.config.num_sps)]

    def unpack(self, x: np.ndarray, anchors: list[np.ndarray], T_goal: np.ndarray) -> np.ndarray:
        plates = [np.eye(4)]
        for k, R_anchor in enumerate(anchors):
            p, g = x[6 * k : 6 * k + 3], x[6 * k + 3 : 6 * k + 6]
            plates.append(make_transform(R_anchor @ cayley(g), p))
        plates.append(T_goal)
        return np.array(plates)

    def start(self, plates: np.ndarray, T_goal: np.ndarray):
        """(x0, parameters, x -> plates): the interior plates re-anchored at themselves."""
        x0, anchors = self.pack(plates, initial_forces(self.config, plates))
        return x0, self.params(T_goal, anchors), lambda x: self.unpack(x, anchors, T_goal)

    def forces(self, x: np.ndarray) -> np.ndarray:
        """(N, 6) N, the solver's leg-force variables."""
        n = self.config.num_sps
        return x[6 * self.n_interior : 6 * self.n_interior + 6 * n].reshape(n, 6) * FORCE_SCALE

    def params(self, T_goal: np.ndarray, anchors: list[np.ndarray]) -> np.ndarray:
        c = self.config
        return np.concatenate(
            [
                T_goal[:3, :3].ravel(order="F"),
                T_goal[:3, 3],
                *[a.ravel(order="F") for a in anchors],
                [c.payload_mass],
                c.payload_point,
            ]
        )

    def bounds(self, options: OptOptions) -> tuple[np.ndarray, np.ndarray]:
        return force_bounds(self.config, self.nx, options)


@functools.lru_cache(maxsize=MODELS_KEPT)
def reduced_model(config: AssemblerConfig) -> ReducedModel:
    """The model of an Assembler, built on first use and reused (configs hash by identity)."""
    return ReducedModel(config)


def optimise(
    config: AssemblerConfig,
    goal_taa: np.ndarray,
    T_init: np.ndarray,
    options: OptOptions = OptOptions(),
    start: str = "given",
    formulation: str = Formulation.REDUCED,
) -> OptResult:
    """OPT from one initial stack.

    Args:
        goal_taa: (6,) end-effector goal, base frame, TAA [m, rad].
        T_init: (N + 1, 4, 4) initial plates (any stack; its plate N is replaced by the goal).
        formulation: "reduced" or "literal".
    """
    goal_taa = np.asarray(goal_taa, dtype=float)
    if finite_array(goal_taa, (6,)) is None:
        raise ValueError(
            f"goal must be 6 finite numbers (x y z m, rx ry rz rad), got {goal_taa.tolist()}"
        )
    T_goal = taa_to_transform(goal_taa)
    if formulation == Formulation.REDUCED:
        solve_once = step_solver(reduced_model(config), T_goal, options)
    elif formulation == Formulation.LITERAL:
        solve_once = step_solver(literal_model(config), T_goal, options)
    else:
        raise ValueError(f"formulation must be 'reduced' or 'literal', got {formulation!r}")
    t0 = time.perf_counter()  # the model is built once per Assembler: not part of a solve
    plates = np.array(T_init, dtype=float)
    plates[-1] = T_goal
    reach = config.num_sps * reach_bound(config)
    if np.linalg.norm(goal_taa[:3]) > reach:
        report = evaluate(config, plates, T_goal)
        return OptResult(
            OptStatus.INFEASIBLE,
            report,
            0,
            time.perf_counter() - t0,
            start,
            "not_solved",
            (f"reach: |goal position| {np.linalg.norm(goal_taa[:3]):.3f} m > {reach:.3f} m",),
        )
    if options.locks.broken(config.num_sps, chain_leg_lengths(config, plates)):
        start = f"{start} (off the locked lengths: IPOPT brings it onto them)"
    step, iterations, converged = refine(solve_once, plates, options)
    report = evaluate(config, step.plates, T_goal)
    broken = options.locks.broken(config.num_sps, report.leg_lengths)
    elapsed = time.perf_counter() - t0
    if step.forces is None and step.status not in INFEASIBLE:
        # No IPOPT run left a usable point (none ran, or each ended in a solver error, whose
        # iterates refine drops): the plates are where the runs started, not an answer,
        # however valid that start stack is.
        return OptResult(
            OptStatus.SOLVER_FAILURE,
            report,
            iterations,
            elapsed,
            start,
            step.status,
            (f"unsolved: no IPOPT run reached a usable point ({step.status})",),
        )
    gap = (
        float("nan")
        if step.forces is None
        else float(np.max(np.abs(step.forces - report.leg_forces)))
    )
    if report.valid and not broken:
        ok = report.max_force <= config.force_max
        return OptResult(
            OptStatus.OPTIMAL if ok else OptStatus.OVER_FORCE_MAX,
            report,
            iterations,
            elapsed,
            start,
            step.status,
            force_gap=gap,
        )
    counted = (
        {"leg_force"} if options.enforce_force_max else set()
    )  # M18 makes forces a constraint
    binding = tuple(
        sorted({v.constraint for v in report.violations if v.constraint != "leg_force" or counted})
    ) + tuple(f"locked leg {b}" for b in broken)
    final = (
        OptStatus.INFEASIBLE
        if step.status in INFEASIBLE or converged
        else OptStatus.SOLVER_FAILURE
    )
    return OptResult(final, report, iterations, elapsed, start, step.status, binding, gap)
