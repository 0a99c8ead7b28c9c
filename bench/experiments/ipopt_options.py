"""OPT under candidate IPOPT options against today's: same goals, one process.

Question: which IPOPT options make OPT faster while keeping the same optima? Candidates
(each on top of the options symbolic.ipopt had before this experiment, which then took
fast_step_computation; compiled NLP functions in every arm): fast step
computation (``fast_step_computation yes``: no iterative refinement of the linear
solves), MUMPS without scaling (``mumps_scaling 0``), and both. The first n goals of each
dataset (seed 1) are solved from the same-SP start by every arm, the arms' order rotating
goal by goal. Per goal and arm: solve time, status, max |leg force|; an arm keeps the
optimum when its status and max force (to SAME_FORCE) equal today's.

Run (repo root, venv): python bench/experiments/ipopt_options.py -n 200 \
    --out bench/results/experiments/ipopt_options.jsonl
"""

from __future__ import annotations

import json

import numpy as np
from _cli import arguments

from assembler_ros.core import datasets, symbolic
from assembler_ros.core.config import load_config
from assembler_ros.core.multistart import PoseRequest, solve

SAME_FORCE = 1e-3  # N
ARMS = {
    "today": {"ipopt.fast_step_computation": "no"},  # the options before this experiment
    "fast_step": {"ipopt.fast_step_computation": "yes"},
    "mumps_unscaled": {"ipopt.mumps_scaling": 0},
    "both": {"ipopt.fast_step_computation": "yes", "ipopt.mumps_scaling": 0},
}
REST_GOAL = np.array([0.0, 0.0, 2.0277404, 0.0, 0.0, 0.0])
_building: dict = {}  # the options of the arm now solving: its model's solvers are built
# lazily, during its own solves only, so each gets its arm's options


def arm(name: str) -> None:
    _building.clear()
    _building.update(ARMS[name])


def _ipopt(name, nlp, max_iter, **kw):
    return _original(name, nlp, max_iter, **kw, extra=dict(_building))


_original = symbolic.ipopt


def main() -> None:
    args = arguments(__doc__, n=200)
    config = load_config()
    symbolic.ipopt = _ipopt
    arms = {name: config.replace() for name in ARMS}  # a model of its own per arm
    for name in ARMS:
        arm(name)
        solve(arms[name], PoseRequest(REST_GOAL))  # untimed warm-up
    rows = []
    names = list(ARMS)
    for kind in ("uniform", "extreme", "repeated"):
        for k, (goal, _) in enumerate(datasets.generate(config, kind, args.n, args.seed)[0]):
            order = names[k % len(names) :] + names[: k % len(names)]
            res = {}
            for name in order:
                arm(name)
                res[name] = solve(arms[name], PoseRequest(goal))
            rows.append(
                {
                    "dataset": kind,
                    "index": k,
                    **{
                        name: {
                            "time": r.solve_time,
                            "status": r.status.value,
                            "max_force": r.max_force,
                        }
                        for name, r in res.items()
                    },
                }
            )
    args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    base = np.array([r["today"]["time"] for r in rows])
    for name in names:
        t = np.array([r[name]["time"] for r in rows])
        same = sum(
            r[name]["status"] == r["today"]["status"]
            and abs(r[name]["max_force"] - r["today"]["max_force"]) <= SAME_FORCE
            for r in rows
        )
        print(
            f"{name}: p50 {1e3 * np.median(t):.1f} ms (x{np.median(t) / np.median(base):.2f}), "
            f"p95 {1e3 * np.percentile(t, 95):.1f} ms; same optimum {same} of {len(rows)}"
        )


if __name__ == "__main__":
    main()
