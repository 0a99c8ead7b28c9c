"""Table 2 "Avg % reduced": is the mean leg force at OPT's optimum pinned by its max?

Question: OPT minimises the max |leg force| (M14), which says nothing about the other
legs; if many poses share the optimal max force, the mean |leg force| (and so Table 2's
average reduction) would depend on where IPOPT happens to stop. From each OPT answer
(one same-SP start) of the first n goals per dataset, re-solve the reduced model with
the max force held at OPT's (t <= t_opt (1 + 1e-6)) and the objective replaced by the
sum of squared leg forces, minimised (the least-loaded such pose) and maximised (a
most-loaded one, locally). Reports the average reduction against SIK at OPT's answer and
at both re-solves, over the goals where SIK and all three are valid.

Run (repo root, venv): python bench/experiments/optimal_face.py -n 300 \
    --out bench/results/experiments/optimal_face.jsonl
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor

import casadi as ca
import numpy as np
from _cli import arguments

from assembler_ros.core import datasets
from assembler_ros.core.config import load_config
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.formulation import FORCE_SCALE, OptOptions
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import reduced_model
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import taa_to_transform

CONFIG = load_config()
HOLD = 1e-6  # relative slack on the held max force
_SOLVERS: dict[int, ca.Function] = {}


def face_solver(sign: int) -> ca.Function:
    """IPOPT on the reduced model with objective sign * sum(tau^2)."""
    if sign not in _SOLVERS:
        m = reduced_model(CONFIG)
        tau = m.nlp["x"][6 * m.n_interior : 6 * m.n_interior + 6 * CONFIG.num_sps]
        nlp = dict(m.nlp, f=sign * ca.sumsqr(tau))
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
        _SOLVERS[sign] = ca.nlpsol("face", "ipopt", nlp, opts)
    return _SOLVERS[sign]


def one(goal: np.ndarray) -> dict:
    T_goal = taa_to_transform(goal)
    sik = evaluate(CONFIG, sik_init(CONFIG, goal).T_base_plate, T_goal)
    opt = solve(CONFIG, PoseRequest(goal)).report
    row: dict = {"sik_valid": bool(sik.valid), "opt_valid": bool(opt.valid)}
    if not (sik.valid and opt.valid):
        return row
    row.update(
        sik_mean=float(np.mean(np.abs(sik.leg_forces))),
        opt_mean=float(np.mean(np.abs(opt.leg_forces))),
        opt_max=opt.max_force,
    )
    m = reduced_model(CONFIG)
    x0, p, unpack = m.start(opt.T_base_plate, T_goal)
    lbx, ubx = (np.array(b, dtype=float) for b in m.bounds(OptOptions()))
    ubx[-1] = opt.max_force / FORCE_SCALE * (1 + HOLD)
    for sign, name in ((1, "least"), (-1, "most")):
        r = face_solver(sign)(
            x0=x0,
            p=p,
            lbx=lbx,
            ubx=ubx,
            lbg=m.gbounds(OptOptions())[0],
            ubg=m.gbounds(OptOptions())[1],
        )
        rep = evaluate(CONFIG, unpack(np.array(r["x"]).ravel()), T_goal)
        row[f"{name}_ok"] = bool(rep.valid and rep.max_force <= opt.max_force * (1 + 10 * HOLD))
        row[f"{name}_mean"] = float(np.mean(np.abs(rep.leg_forces)))
    return row


def main() -> None:
    args = arguments(__doc__, n=300)
    with ProcessPoolExecutor(2) as pool, args.out.open("w") as f:
        for kind in ("uniform", "extreme", "repeated"):
            goals = [g for g, _ in datasets.generate(CONFIG, kind, args.n, args.seed)[0]]
            rows = list(pool.map(one, goals, chunksize=4))
            ok = [r for r in rows if r.get("least_ok") and r.get("most_ok")]

            def reduced(key: str, ok: list[dict] = ok) -> float:
                return round(float(100 * np.mean([1 - r[key] / r["sik_mean"] for r in ok])), 2)

            summary = {
                "dataset": kind,
                "goals": args.n,
                "both_valid": sum("opt_mean" in r for r in rows),
                "face_solved": len(ok),
                "avg_reduced_at_opt": reduced("opt_mean"),
                "avg_reduced_least_loaded": reduced("least_mean"),
                "avg_reduced_most_loaded": reduced("most_mean"),
                "median_spread_of_mean_N": round(
                    float(np.median([r["most_mean"] - r["least_mean"] for r in ok])), 3
                ),
            }
            f.write(json.dumps(summary) + "\n")
            f.flush()
            print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
