"""``assembler bench batch``: goals/s of the batch seam, the default pool against Dask.

The same goals (the first n of the Uniform dataset) run through :mod:`assembler_ros.batch`
once per scheduler and repeat, in turn (pool, local:2, pool, local:2, ...), so a drift
in the machine's load hits every scheduler alike. Per run: the time to open the cluster,
to solve every goal (first submission to last result) and to close it; goals/s over the
solving and end to end; and how busy the workers were (sum of in-worker solve times /
(workers x solving time)), whose shortfall from 1 is the scheduling overhead plus the
tail. Every run's answers must agree with the first run's (statuses, max forces).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.bench.poses import load_or_generate
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.multistart import PoseRequest, solve

AGREE_TOL = 1e-9  # N: the same goal, solved anywhere, must give the same max force


def run_once(
    config: AssemblerConfig, goals: list[np.ndarray], spec: str | None, workers: int
) -> tuple[dict, list[dict]]:
    """(the run's timings, one row per goal) for one scheduler."""
    where = batch.parse_scheduler(spec, workers)
    requests = [PoseRequest(g) for g in goals]
    rows: list[dict] = []
    t0 = time.perf_counter()
    with batch.connect(where) as cluster:
        t1 = time.perf_counter()
        for k, r in tqdm(
            batch.run(cluster, solve, config, list(enumerate(requests))),
            total=len(goals),
            desc=spec or "pool",
            file=sys.stderr,
            leave=False,
        ):
            rows.append(
                {
                    "index": k,
                    "status": r.status.value,
                    "max_force": r.max_force,
                    "solve_time": r.solve_time,
                    "done_at": time.perf_counter() - t1,
                }
            )
        t2 = time.perf_counter()
        slots = cluster.slots
    t3 = time.perf_counter()
    busy = sum(r["solve_time"] for r in rows) / (slots * (t2 - t1))
    run = {
        "scheduler": spec or "pool",
        "where": where.describe(),
        "workers": slots,
        "goals": len(goals),
        "chunk": batch.chunk_size(len(goals), slots),
        "startup_s": t1 - t0,
        "solve_s": t2 - t1,
        "shutdown_s": t3 - t2,
        "goals_per_s": len(goals) / (t2 - t1),
        "end_to_end_goals_per_s": len(goals) / (t3 - t0),
        "busy_fraction": busy,
    }
    return run, sorted(rows, key=lambda r: r["index"])


def disagreements(reference: list[dict], rows: list[dict]) -> tuple[int, float]:
    """(goals whose status differs, max |max-force difference| N) between two runs' rows."""
    statuses = sum(a["status"] != b["status"] for a, b in zip(reference, rows))
    forces = max(
        (
            abs(a["max_force"] - b["max_force"])
            for a, b in zip(reference, rows)
            if np.isfinite(a["max_force"]) and np.isfinite(b["max_force"])
        ),
        default=0.0,
    )
    return statuses, forces


def format_table(runs: list[dict]) -> str:
    lines = [
        "| Run | Scheduler | Workers | Chunk | Startup (s) | Solving (s) | Shutdown (s) | "
        "Goals/s solving | "
        "Goals/s end to end | Workers busy | Status differences | Max force difference (N) |",
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for k, r in enumerate(runs):
        lines.append(
            f"| {k} | {r['scheduler']} | {r['workers']} | {r['chunk']} | {r['startup_s']:.2f} | "
            f"{r['solve_s']:.1f} | {r['shutdown_s']:.2f} | {r['goals_per_s']:.2f} | "
            f"{r['end_to_end_goals_per_s']:.2f} | {100 * r['busy_fraction']:.1f} % | "
            f"{r['status_differences']} | {r['max_force_difference']:.1e} |"
        )
    lines += ["", "Mean per scheduler:", ""]
    for spec in dict.fromkeys(r["scheduler"] for r in runs):
        mine = [r for r in runs if r["scheduler"] == spec]
        lines.append(
            f"- {spec}: {np.mean([r['goals_per_s'] for r in mine]):.2f} goals/s solving, "
            f"{np.mean([r['end_to_end_goals_per_s'] for r in mine]):.2f} end to end, workers busy "
            f"{100 * np.mean([r['busy_fraction'] for r in mine]):.1f} % ({len(mine)} run(s))"
        )
    return "\n".join(lines)


def main(
    config: AssemblerConfig,
    n: int,
    seed: int,
    workers: int,
    schedulers: list[str],
    repeats: int,
    out_dir: Path,
    data_dir: Path | None,
    command: str,
) -> int:
    for spec in schedulers:
        batch.parse_scheduler(spec, workers)  # a bad one fails before any run
    out_dir.mkdir(parents=True, exist_ok=True)
    goals, _ = load_or_generate(config, "uniform", n, seed, data_dir)
    runs: list[dict] = []
    reference: list[dict] | None = None
    t0 = time.perf_counter()
    with (
        open(out_dir / "runs.jsonl", "w") as runs_out,
        open(out_dir / "goals.jsonl", "w") as goals_out,
    ):
        for rep in range(repeats):
            for spec in schedulers:
                print(f"[bench] run {len(runs)}: {spec}, {n} goals", file=sys.stderr)
                run, rows = run_once(config, goals, spec, workers)
                reference = reference or rows
                run["status_differences"], run["max_force_difference"] = disagreements(
                    reference, rows
                )
                runs.append({"run": len(runs), "repeat": rep, **run})
                runs_out.write(json.dumps(runs[-1]) + "\n")
                for r in rows:
                    goals_out.write(json.dumps({"run": runs[-1]["run"], **r}) + "\n")
    agree = all(
        r["status_differences"] == 0 and r["max_force_difference"] <= AGREE_TOL for r in runs
    )
    report = (
        f"# assembler bench batch\n\nCommand: `{command}`\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; "
        f"wall time {time.perf_counter() - t0:.0f} s; {n} Uniform goals (seed {seed}), "
        f"OPT one same-SP start "
        f"each; payload {config.payload_mass:g} kg. "
        f"Raw rows: runs.jsonl (one per run), goals.jsonl "
        f"(one per run and goal).\n\n{format_table(runs)}\n\n"
        f"Every run agrees with run 0 (same statuses, max forces within {AGREE_TOL:g} N): "
        f"{'yes' if agree else 'NO'}.\n"
    )
    print(report)
    (out_dir / "results.md").write_text(report)
    return 0 if agree else 1
