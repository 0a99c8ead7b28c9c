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
from _cli import arguments, plan_variants

from assembler_ros.core.config import load_config
from assembler_ros.core.planner import PlanSettings, PlanStatus

SETTINGS = {"cold": False, "warm": True}


def main() -> None:
    args = arguments(__doc__, n=100)
    config = load_config()
    base = PlanSettings()
    variants = {
        name: dataclasses.replace(base, trust=dataclasses.replace(base.trust, warm_start=warm))
        for name, warm in SETTINGS.items()
    }

    def record(r) -> dict:
        ok = r.status is PlanStatus.OK
        return {
            "planned_max_force": r.planned_metrics.max_force if ok else None,
            "max_force": r.metrics.max_force if ok else None,
            "planned_behaved": bool(r.planned_metrics.behaved) if ok else None,
        }

    rows = plan_variants(config, variants, args.n, args.seed, record)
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
