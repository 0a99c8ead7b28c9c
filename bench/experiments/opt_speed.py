"""Where one compiled OPT's time goes, and which IPOPT options cut it: same goals, one process.

Question: can the one-start OPT (compiled NLP functions, same-SP start) reach p50 10 ms
without moving an optimum? Each arm is today's solver with some IPOPT options on top
(ARMS: "before" restores the options this experiment replaced, "today" adds none, the
other candidates are on top of "before" unless named today_*), on a model of its own (a
``config.replace()`` copy) whose solvers are built lazily under that arm's options. The
first n goals of each dataset (seed 1) are solved by every arm, the arms' order rotating
goal by goal so drift on a shared machine hits all alike. Per goal and arm: solve time
(OptResult.solve_time, as ``assembler bench poses`` times it), iterations, status, max
|leg force|, and IPOPT's wall time in each NLP function (CasADi's t_wall_nlp_* of the
last run); an arm keeps the optimum when its status and max force (to SAME_FORCE) equal
those of "before".

Found (300 goals, 2 cores shared with other work, load 3.5-4): Python is ~2 ms of a
solve (the numpy evaluate() of the answer ~1.3 ms, the start's statics ~0.6 ms), IPOPT's
NLP functions ~2 ms, IPOPT and MUMPS the rest. MUMPS without its scalings and with AMD
ordering ("today") is the one candidate that saves time (p50 x0.88, per goal x0.87, faster
on 87 % of goals) with the same iterations and optimum on 300 of 300; the barrier options
tried change iterations and move optima (268-290 of 300), none is faster.

Run (repo root, venv, plain priority): python bench/experiments/opt_speed.py -n 100 \
    --out bench/results/experiments/opt_speed.jsonl.gz
"""

from __future__ import annotations

import json

import numpy as np
from _cli import arguments, open_out

from assembler_ros.core import datasets, opt, symbolic
from assembler_ros.core.config import load_config
from assembler_ros.core.multistart import PoseRequest, solve

SAME_FORCE = 1e-3  # N
# the options before this experiment: MUMPS's automatic scalings and ordering (IPOPT's
# defaults: row and column scaling 77, at every factorization; permutation scaling 7;
# pivot order 7)
BEFORE: dict[str, int | float | str] = {
    "ipopt.mumps_scaling": 77,
    "ipopt.mumps_permuting_scaling": 7,
    "ipopt.mumps_pivot_order": 7,
}
ARMS: dict[str, dict[str, int | float | str]] = {
    "before": BEFORE,
    # what this experiment kept (symbolic.ipopt's plain_mumps, opt.ReducedModel.solver):
    # both scalings off, AMD ordering (pivot order 0)
    "today": {},
    "today_auto_order": {"ipopt.mumps_pivot_order": 7},  # both scalings off
    "mumps_scaling_0": {**BEFORE, "ipopt.mumps_scaling": 0},
    "mumps_permuting_scaling_0": {**BEFORE, "ipopt.mumps_permuting_scaling": 0},
    "nlp_unscaled": {**BEFORE, "ipopt.nlp_scaling_method": "none"},
    "no_soc": {**BEFORE, "ipopt.max_soc": 0},
    "bound_push_1e-6": {**BEFORE, "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6},
    # fewer iterations: the barrier's start and decrease
    "mu_init_1e-3": {**BEFORE, "ipopt.mu_init": 1e-3},
    "mu_init_5e-2": {**BEFORE, "ipopt.mu_init": 5e-2},
    "mu_fast_decrease": {
        **BEFORE,
        "ipopt.mu_linear_decrease_factor": 0.1,
        "ipopt.mu_superlinear_decrease_power": 1.8,
    },
    "barrier_tol_factor_50": {**BEFORE, "ipopt.barrier_tol_factor": 50},
    "mu_adaptive": {**BEFORE, "ipopt.mu_strategy": "adaptive"},
}
REFERENCE = "before"  # whose optima the others must keep
NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
REST_GOAL = np.array([0.0, 0.0, 2.0277404, 0.0, 0.0, 0.0])
_building: dict = {}  # the options of the arm now solving: its solvers get them when built


def _ipopt(name, nlp, max_iter, **kw):
    return _original(name, nlp, max_iter, **kw, extra=dict(_building))


_original = symbolic.ipopt


def run(config, name: str, goal: np.ndarray) -> dict:
    _building.clear()
    _building.update(ARMS[name])
    r = solve(config, PoseRequest(goal))
    stats = opt.reduced_model(config).solver(500).stats()  # the last run (k = 500 mostly)
    return {
        "time": r.solve_time,
        "iterations": r.iterations,
        "status": r.status.value,
        "max_force": r.max_force,
        **{f"t_{f}": stats.get(f"t_wall_{f}", float("nan")) for f in NLP_FUNCTIONS},
    }


def main() -> None:
    args = arguments(__doc__, n=100)
    config = load_config()
    symbolic.ipopt = _ipopt
    arms = {name: config.replace() for name in ARMS}  # a model of its own per arm
    for name in ARMS:
        run(arms[name], name, REST_GOAL)  # untimed warm-up (loads the library)
    names = list(ARMS)
    rows = []
    for kind in ("uniform", "extreme", "repeated"):
        for k, (goal, _) in enumerate(datasets.generate(config, kind, args.n, args.seed)[0]):
            order = names[k % len(names) :] + names[: k % len(names)]
            res = {name: run(arms[name], name, goal) for name in order}
            rows.append({"dataset": kind, "index": k, **{name: res[name] for name in names}})
    with open_out(args.out) as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))
    base = np.array([r[REFERENCE]["time"] for r in rows])
    for name in names:
        t = np.array([r[name]["time"] for r in rows])
        its = np.array([r[name]["iterations"] for r in rows])
        nlp = np.array([sum(r[name][f"t_{f}"] for f in NLP_FUNCTIONS) for r in rows])
        same = sum(
            r[name]["status"] == r[REFERENCE]["status"]
            and abs(r[name]["max_force"] - r[REFERENCE]["max_force"]) <= SAME_FORCE
            for r in rows
        )
        paired = t / base
        print(
            f"{name}: p50 {1e3 * np.median(t):.2f} ms (x{np.median(t) / np.median(base):.2f}; "
            f"per goal x{np.median(paired):.3f}, faster on {np.mean(paired < 1):.0%}), "
            f"p95 {1e3 * np.percentile(t, 95):.2f} ms; iterations p50 {np.median(its):g} "
            f"mean {its.mean():.1f}; NLP functions p50 {1e3 * np.median(nlp):.2f} ms; "
            f"same optimum {same} of {len(rows)}"
        )


if __name__ == "__main__":
    main()
