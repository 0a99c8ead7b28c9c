"""Table 3 naive rows: which endpoints and which reading of "behaved" give the paper's.

Question: the paper's naive planner interpolates leg lengths "between the initial and
target poses" without saying which poses, and 5.3 defines behaved as "the maximum leg
forces mid-motion do not exceed the maximum forces at the starting or ending pose".
For the first n consecutive pairs (k, k + 1 mod n) of each dataset (seed 1), the naive
method between three kinds of endpoints: OPT (ours; what the bench uses), SIK, and the
generated stacks (GEN, which carry leg lengths in the dataset files). Each plan is read
three ways: behaved as the max over all legs mid-path <= the larger endpoint max
(``max``, ours), <= the smaller endpoint max (``min``), and per leg (``per_leg``: no leg
exceeds its own larger endpoint force). Force-valid follows each reading. Percentages
are of all n pairs (a pair whose endpoints are not both valid, or whose plan fails,
counts as neither).

Run (repo root, venv): python bench/experiments/naive_endpoints.py -n 200 \
    --out bench/results/experiments/naive_endpoints.jsonl
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from _cli import arguments

from assembler_ros.core import datasets
from assembler_ros.core.config import load_config
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.core.sik import sik_init
from assembler_ros.core.trajectory import BEHAVED_TOL
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.core.trust_region import TrustRegionSettings

CONFIG = load_config()
F_MAX = CONFIG.force_max
READINGS = ("max", "min", "per_leg")


def readings(result) -> dict | None:
    """Each reading's (behaved, force-valid) of an ok plan; None for a failed one."""
    if result.status is not PlanStatus.OK:
        return None
    F = np.abs([r.leg_forces for r in result.path.reports])  # (W, N, 6) N
    peaks = F.reshape(len(F), -1).max(axis=1)
    hi, lo = max(peaks[0], peaks[-1]), min(peaks[0], peaks[-1])
    mid = peaks[1:-1].max() if len(peaks) > 2 else 0.0
    under = bool(np.all(peaks <= F_MAX))
    behaved = {
        "max": mid <= hi + BEHAVED_TOL,
        "min": mid <= lo + BEHAVED_TOL,
        "per_leg": bool(np.all(F[1:-1] <= np.maximum(F[0], F[-1]) + BEHAVED_TOL)),
    }
    out = {"mid_over_ends": float(mid / hi), "under_f_max": under}
    for name, b in behaved.items():
        out[f"behaved_{name}"] = bool(b)
        out[f"force_valid_{name}"] = under or (bool(b) and hi > F_MAX)
    return out


def endpoints(job: tuple[np.ndarray, np.ndarray]) -> dict[str, np.ndarray | None]:
    goal, gen = job
    margin = TrustRegionSettings().cosine_margin  # the bench's endpoint settings
    opt = solve(CONFIG, PoseRequest(goal, options=OptOptions(cosine_margin=margin))).report
    sik = evaluate(CONFIG, sik_init(CONFIG, goal).T_base_plate, taa_to_transform(goal))
    return {
        "opt": opt.T_base_plate if opt.valid else None,
        "sik": sik.T_base_plate if sik.valid else None,
        "gen": gen,
    }


def naive(job) -> dict | None:
    goal, a, b = job
    if a is None or b is None:
        return None
    return readings(plan(CONFIG, goal, a, PlanSettings(method="naive"), goal_plates=b))


def main() -> None:
    args = arguments(__doc__, n=200)
    n = args.n
    with ProcessPoolExecutor(2) as pool, args.out.open("w") as f:
        for kind in ("uniform", "extreme", "repeated"):
            stacks = datasets.generate(CONFIG, kind, n, args.seed)[0]
            ends = list(pool.map(endpoints, stacks, chunksize=4))
            for source in ("opt", "sik", "gen"):
                jobs = [
                    (stacks[(k + 1) % n][0], ends[k][source], ends[(k + 1) % n][source])
                    for k in range(n)
                ]
                plans = [r for r in pool.map(naive, jobs, chunksize=4) if r is not None]
                row = {"dataset": kind, "endpoints": source, "pairs": n, "planned": len(plans)}
                for name in READINGS:
                    for metric in ("behaved", "force_valid"):
                        key = f"{metric}_{name}"
                        row[f"pct_{key}"] = round(100 * sum(p[key] for p in plans) / n, 1)
                row["pct_under_f_max"] = round(100 * sum(p["under_f_max"] for p in plans) / n, 1)
                row["median_mid_over_ends"] = (
                    round(float(np.median([p["mid_over_ends"] for p in plans])), 3)
                    if plans
                    else None
                )
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
