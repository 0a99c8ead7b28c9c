"""Trust-region planning with and without warm-started steps: same pairs, one process.

Question: does starting each step problem from the last accepted step's IPOPT multipliers
(TrustRegionSettings.warm_start) save time, and does it change the plans? The first n
consecutive pairs (k, k + 1) of each dataset (seed 1) are planned with both settings,
alternating pair by pair (cold first on even pairs), between the same OPT endpoints (the
bench's endpoint settings). Per pair and setting: status, planning time, step problems
solved, iterates, planned and every-waypoint max force and behaved.

Run (repo root, venv): python bench/experiments/trust_warm_start.py -n 100 \
    --out bench/results/experiments/trust_warm_start.jsonl
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
from _cli import arguments

from assembler_ros.core import datasets
from assembler_ros.core.config import load_config
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan

SETTINGS = {"cold": False, "warm": True}


def main() -> None:
    args = arguments(__doc__, n=100)
    config = load_config()
    base = PlanSettings()
    margin = OptOptions(cosine_margin=base.trust.cosine_margin)
    rows = []
    for kind in ("uniform", "extreme", "repeated"):
        goals = [g for g, _ in datasets.generate(config, kind, args.n + 1, args.seed)[0]]
        ends = [solve(config, PoseRequest(g, options=margin)).report for g in goals]
        for k in range(args.n):
            if not (ends[k].valid and ends[k + 1].valid):
                continue
            order = list(SETTINGS) if k % 2 == 0 else list(reversed(SETTINGS))
            row: dict = {"dataset": kind, "pair": k}
            for name in order:
                settings = dataclasses.replace(
                    base, trust=dataclasses.replace(base.trust, warm_start=SETTINGS[name])
                )
                r = plan(
                    config,
                    goals[k + 1],
                    ends[k].T_base_plate,
                    settings,
                    goal_plates=ends[k + 1].T_base_plate,
                )
                ok = r.status is PlanStatus.OK
                row[name] = {
                    "status": r.status.value,
                    "planning_time": r.planning_time,
                    "steps_solved": r.trust_iterations,
                    "planned_max_force": r.planned_metrics.max_force if ok else None,
                    "max_force": r.metrics.max_force if ok else None,
                    "planned_behaved": bool(r.planned_metrics.behaved) if ok else None,
                }
            rows.append(row)
    args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    both = [r for r in rows if r["cold"]["status"] == r["warm"]["status"] == "ok"]
    cold = np.array([r["cold"]["planning_time"] for r in rows])
    warm = np.array([r["warm"]["planning_time"] for r in rows])
    print(
        f"{len(rows)} pairs; ok cold {sum(r['cold']['status'] == 'ok' for r in rows)}, warm "
        f"{sum(r['warm']['status'] == 'ok' for r in rows)}; planning p50 cold "
        f"{np.median(cold):.3f} s, warm {np.median(warm):.3f} s (ratio "
        f"{np.median(warm) / np.median(cold):.2f}; means {warm.mean() / cold.mean():.2f}); "
        f"planned behaved cold {sum(bool(r['cold']['planned_behaved']) for r in both)}, warm "
        f"{sum(bool(r['warm']['planned_behaved']) for r in both)} of {len(both)}; median "
        f"|max force difference| "
        f"{np.median([abs(r['cold']['max_force'] - r['warm']['max_force']) for r in both]):.2f} N"
    )


if __name__ == "__main__":
    main()
