"""The experiments' shared command line (--out FILE, -n and --seed where they take them),
and the trajectory experiments' pairs."""

from __future__ import annotations

import argparse
import gzip
import io
from pathlib import Path


def arguments(doc: str, n: int | None = None, seed: int = 1) -> argparse.Namespace:
    """Parsed arguments of an experiment whose module docstring is ``doc``; ``-n`` only
    when it samples n cases. The output file's folder is made."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON Lines output")
    if n is not None:
        ap.add_argument("-n", type=int, default=n, help="cases per dataset")
    ap.add_argument("--seed", type=int, default=seed)
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    return args


def open_out(path: Path) -> io.TextIOBase:
    """The output for writing: gzip (mtime 0) when it ends in .gz, else plain text."""
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.GzipFile(path, "wb", mtime=0))
    return path.open("w")


def plan_variants(config, variants: dict, n: int, seed: int, record) -> list[dict]:
    """Every dataset's first n consecutive pairs (k, k + 1) whose OPT endpoints (the
    planner's endpoint settings) are both valid, planned with each of ``variants``
    (name -> PlanSettings), the order reversed on odd pairs. One row per pair: dataset,
    pair, and per variant its status, planning time (s), step problems solved and
    ``record(result)`` (a dict of more)."""
    import numpy as np  # the experiments' heavy imports stay out of argument parsing

    from assembler_ros.core import datasets
    from assembler_ros.core.multistart import PoseRequest, solve
    from assembler_ros.core.opt import OptOptions
    from assembler_ros.core.planner import PlanSettings, plan

    margin = OptOptions(cosine_margin=PlanSettings().trust.cosine_margin)
    rows = []
    for kind in ("uniform", "extreme", "repeated"):
        goals = [np.asarray(g) for g, _ in datasets.generate(config, kind, n + 1, seed)[0]]
        ends = [solve(config, PoseRequest(g, options=margin)).report for g in goals]
        for k in range(n):
            if not (ends[k].valid and ends[k + 1].valid):
                continue
            row: dict = {"dataset": kind, "pair": k}
            for name in list(variants)[:: 1 if k % 2 == 0 else -1]:
                r = plan(
                    config,
                    goals[k + 1],
                    ends[k].T_base_plate,
                    variants[name],
                    goal_plates=ends[k + 1].T_base_plate,
                )
                row[name] = {
                    "status": r.status.value,
                    "planning_time": r.planning_time,
                    "steps_solved": r.trust_iterations,
                    **record(r),
                }
            rows.append(row)
    return rows
