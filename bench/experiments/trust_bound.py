"""The trust region's dense-path force bound: which step headroom, and what it costs.

Question: with every dense waypoint held within the endpoints' max force + path_force_tol
(TrustRegionSettings), how far below the endpoints' max should each step be held
(step_headroom), and what does the bound cost against the paper's unbounded Algorithm 1
(path_force_tol None)? The first n consecutive pairs (k, k + 1) of each dataset (seed 1)
are planned with every variant, the order reversed on odd pairs, between the same OPT
endpoints (the bench's endpoint settings). Per pair and variant: status, planning time,
step problems solved, the dense path's overshoot (mid-path max minus the endpoints' max,
N), planned-pose behaved, and whether the unbounded fallback was taken.

Found (n = 30 pairs per dataset, one run on a quiet 2-core machine): every bounded variant
keeps every pair within the bound (90 of 90) and planned-behaved, with no fallback; the
unbounded Algorithm 1 keeps 28 of 90 within 1 N (overshoot median 8-14 N, max 71 N). The
bound costs x1.47-2.30 the unbounded p50 (0.28-0.33 s): headroom 0 N x1.68 / 2.12 / 1.77,
2 N x1.47 / 2.30 / 1.55, 5 N x1.73 / 2.14 / 1.70, 10 N x1.65 / 2.17 / 1.47 (U / E / R), so
with the headroom applied only once the path is below it, its size hardly matters here;
the default stays 5 N.

Run (repo root, venv): python bench/experiments/trust_bound.py -n 30 \
    --out bench/results/experiments/trust_bound.jsonl
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
from _cli import arguments, plan_variants

from assembler_ros.core.config import load_config
from assembler_ros.core.planner import PlanSettings, PlanStatus
from assembler_ros.core.trust_region import PATH_FORCE_TOL

#: variant -> (path_force_tol N or None, step_headroom N)
VARIANTS = {
    "unbounded": (None, 0.0),
    "headroom_0": (PATH_FORCE_TOL, 0.0),
    "headroom_2": (PATH_FORCE_TOL, 2.0),
    "headroom_5": (PATH_FORCE_TOL, 5.0),
    "headroom_10": (PATH_FORCE_TOL, 10.0),
}


def main() -> None:
    args = arguments(__doc__, n=30)
    config = load_config()
    base = PlanSettings()
    variants = {
        name: dataclasses.replace(
            base,
            trust=dataclasses.replace(base.trust, path_force_tol=tol, step_headroom=headroom),
        )
        for name, (tol, headroom) in VARIANTS.items()
    }

    def record(r) -> dict:
        ok = r.status is PlanStatus.OK
        return {
            "over": r.metrics.max_force_mid - r.metrics.max_force_ends if ok else None,
            "planned_behaved": bool(r.planned_metrics.behaved) if ok else None,
            "fallback": "no path within" in r.reason,
        }

    rows = plan_variants(config, variants, args.n, args.seed, record)
    args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    base_time = {
        k: np.median([r["unbounded"]["planning_time"] for r in rows if r["dataset"] == k])
        for k in ("uniform", "extreme", "repeated")
    }
    for name in VARIANTS:
        for kind in ("uniform", "extreme", "repeated"):
            rs = [r[name] for r in rows if r["dataset"] == kind]
            over = [x["over"] for x in rs if x["over"] is not None]
            t = np.median([x["planning_time"] for x in rs])
            print(
                f"{name:12s} {kind:9s} pairs {len(rs)} ok {sum(x['status'] == 'ok' for x in rs)} "
                f"within {sum(o <= PATH_FORCE_TOL for o in over)} planned-behaved "
                f"{sum(bool(x['planned_behaved']) for x in rs)} fallback "
                f"{sum(x['fallback'] for x in rs)} solves "
                f"{np.mean([x['steps_solved'] for x in rs]):.1f} "
                f"p50 {t:.3f} s (x{t / base_time[kind]:.2f} unbounded) over median "
                f"{np.median(over):.2f} max {np.max(over):.2f} N"
            )


if __name__ == "__main__":
    main()
