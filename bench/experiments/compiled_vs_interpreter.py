"""OPT on compiled NLP functions against CasADi's interpreter: same goals, one process.

Question: does solving on the cached compiled library (assembler_ros.core.compiled) change
the answers, and how much time does it save? The first n goals of each dataset (seed 1)
are solved from the same-SP start with both builds, alternating goal by goal (compiled
first on even goals, interpreter first on odd ones) so drift on a shared machine hits both
alike. Per goal: both solve times, statuses, max |leg force|. The compiled library must be
built (or cached) before the timed solves: the first solve of each build is untimed.

Run (repo root, venv): python bench/experiments/compiled_vs_interpreter.py \
    --out bench/results/experiments/compiled_vs_interpreter.jsonl
"""

from __future__ import annotations

import json
import os

import numpy as np
from _cli import arguments

from assembler_ros.core import compiled, datasets
from assembler_ros.core.config import load_config
from assembler_ros.core.multistart import PoseRequest, solve

SAME_FORCE = 1e-6  # N: answers of the two builds agree to this


def build(config, mode: str):
    """A copy of ``config`` (so a model of its own) whose solvers were built with
    ``ASSEMBLER_CASADI_COMPILE=mode``, warmed by one untimed solve."""
    os.environ[compiled.COMPILE_ENV] = mode
    own = config.replace()
    solve(own, PoseRequest(np.array([0.0, 0.0, 2.0277404, 0.0, 0.0, 0.0])))
    return own


def main() -> None:
    args = arguments(__doc__, n=300)
    config = load_config()
    builds = {"compiled": build(config, "1"), "interpreter": build(config, "0")}
    rows = []
    for kind in ("uniform", "extreme", "repeated"):
        for k, (goal, _) in enumerate(datasets.generate(config, kind, args.n, args.seed)[0]):
            order = list(builds) if k % 2 == 0 else list(reversed(builds))
            res = {name: solve(builds[name], PoseRequest(goal)) for name in order}
            rows.append(
                {
                    "dataset": kind,
                    "index": k,
                    **{
                        f"{name}_{field}": value
                        for name, r in res.items()
                        for field, value in (
                            ("time", r.solve_time),
                            ("status", r.status.value),
                            ("max_force", r.max_force),
                        )
                    },
                }
            )
    args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    c = np.array([r["compiled_time"] for r in rows])
    i = np.array([r["interpreter_time"] for r in rows])
    same = sum(
        r["compiled_status"] == r["interpreter_status"]
        and abs(r["compiled_max_force"] - r["interpreter_max_force"]) <= SAME_FORCE
        for r in rows
    )
    print(
        f"{len(rows)} goals: p50 compiled {1e3 * np.median(c):.1f} ms, interpreter "
        f"{1e3 * np.median(i):.1f} ms (ratio {np.median(c) / np.median(i):.2f}); p95 "
        f"{1e3 * np.percentile(c, 95):.1f} / {1e3 * np.percentile(i, 95):.1f} ms; mean ratio "
        f"{c.mean() / i.mean():.2f}; same status and max force (1e-6 N): {same}"
    )


if __name__ == "__main__":
    main()
