"""``assembler bench poses``: the paper's Tables 1-2 and Figures 7-8 on our datasets.

For each dataset (Uniform, Extreme, Repeated; n goals each): the generated stack (GEN),
SIK, and OPT from the same-SP start (one start), then multi-start OPT on the goals that
one start left over f_max; the paper-literal formulation side by side with ours on the
first goals; tables printed in the paper's layout beside the paper's numbers, and PNG
plots. Times are wall-clock per solve, measured inside the worker that ran it.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.core import datasets
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.multistart import PoseRequest, best_of, solve
from assembler_ros.core.opt import OptResult, OptStatus, optimise
from assembler_ros.core.pose_document import plates_from_document
from assembler_ros.core.same_sp import same_sp_init
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import taa_to_transform

KINDS = ("uniform", "extreme", "repeated")
#: Paper Table 1 (out of 10,000): (valid, force-valid) per dataset and solver.
PAPER_TABLE1 = {
    "uniform": {"GEN": (10000, 627), "SIK": (9048, 4416), "OPT": (10000, 9895)},
    "extreme": {"GEN": (10000, 323), "SIK": (8905, 3459), "OPT": (10000, 9903)},
    "repeated": {"GEN": (10000, 1479), "SIK": (2191, 187), "OPT": (10000, 8317)},
}
#: Paper Table 2: avg % reduced, avg max % reduced, % improved, avg OPT time (s).
PAPER_TABLE2 = {
    "uniform": (34.03, 57.4, 100, 1.15),
    "extreme": (33.85, 58.51, 100, 1.18),
    "repeated": (37.81, 64.67, 100, 1.19),
}


@dataclasses.dataclass(frozen=True)
class DatasetRun:
    kind: str
    goals: list[np.ndarray]
    gen: list[PoseReport]
    sik: list[PoseReport]
    opt: list[OptResult]
    multi: list[OptResult]  # best of the single start and the extra starts
    literal_pairs: list[tuple[OptResult, OptResult]]  # (ours, literal) on the same goals


def _bar(total: int, desc: str):
    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)


def load_or_generate(config: AssemblerConfig, kind: str, n: int, seed: int, data_dir: Path | None):
    """(goals, GEN reports): the first n records of <data_dir>/<kind>.jsonl, else generated."""
    path = data_dir / f"{kind}.jsonl" if data_dir else None
    if path and path.is_file():
        goals, gen = [], []
        for line in path.read_text().splitlines()[:n]:
            rec = json.loads(line)
            goals.append(np.array(rec["goal"]))
            gen.append(evaluate(config, plates_from_document(rec["gen"], config.num_sps)))
        if len(goals) == n:
            return goals, gen
    stacks, summary = datasets.generate(config, kind, n, seed, _bar)
    print(f"  {summary.describe()}", file=sys.stderr)
    return [g for g, _ in stacks], [evaluate(config, p) for _, p in stacks]


def _solve_all(
    cluster: batch.Cluster, config: AssemblerConfig, requests: list[PoseRequest], desc: str
) -> list[OptResult]:
    bar = _bar(len(requests), desc)
    try:
        return batch.run_ordered(cluster, solve, config, requests, bar)
    finally:
        bar.close()


def run_dataset(
    config: AssemblerConfig,
    kind: str,
    n: int,
    seed: int,
    starts: int,
    cluster: batch.Cluster,
    literal_n: int,
    data_dir: Path | None,
) -> DatasetRun:
    goals, gen = load_or_generate(config, kind, n, seed, data_dir)
    sik = []
    for g in tqdm(goals, desc=f"{kind} SIK", file=sys.stderr, leave=False):
        sik.append(evaluate(config, sik_init(config, g).T_base_plate, taa_to_transform(g)))
    opt = _solve_all(cluster, config, [PoseRequest(g) for g in goals], f"{kind} OPT")
    retry = [k for k, r in enumerate(opt) if not r.report.force_valid]
    multi = list(opt)
    extra = _solve_all(
        cluster,
        config,
        [PoseRequest(goals[k], starts=starts, seed=k) for k in retry],
        f"{kind} multi-start",
    )
    for k, r in zip(retry, extra):
        multi[k] = best_of([opt[k], r])
    pairs = []
    for g in tqdm(
        goals[:literal_n], desc=f"{kind} literal vs reduced", file=sys.stderr, leave=False
    ):
        init = same_sp_init(config, g).T_base_plate
        pairs.append(
            (
                optimise(config, g, init, start="same"),
                optimise(config, g, init, start="same", formulation="literal"),
            )
        )
    return DatasetRun(kind, goals, gen, sik, opt, multi, pairs)


# --- raw rows ----------------------------------------------------------------


def _report_row(r: PoseReport) -> dict:
    return {
        "valid": bool(r.valid),
        "force_valid": bool(r.force_valid),
        "max_force": float(r.max_force),
        "mean_abs_force": _mean_abs(r),
    }


def _opt_row(r: OptResult) -> dict:
    return {"status": r.status.value, "solve_time": r.solve_time, **_report_row(r.report)}


def goal_rows(run: DatasetRun) -> list[dict]:
    """One row per goal: everything Tables 1-2 and Figures 7-8 are computed from (forces N,
    max and mean of |leg force|; times s)."""
    return [
        {
            "dataset": run.kind,
            "index": k,
            "goal": np.asarray(g).tolist(),
            "gen": _report_row(gen),
            "sik": _report_row(sik),
            "opt": _opt_row(opt),
            "multi": _opt_row(multi),
        }
        for k, (g, gen, sik, opt, multi) in enumerate(
            zip(run.goals, run.gen, run.sik, run.opt, run.multi)
        )
    ]


def literal_rows(run: DatasetRun) -> list[dict]:
    """One row per goal of the literal-vs-reduced comparison."""
    return [
        {"dataset": run.kind, "index": k, "reduced": _opt_row(ours), "literal": _opt_row(lit)}
        for k, (ours, lit) in enumerate(run.literal_pairs)
    ]


# --- tables ------------------------------------------------------------------


def _mean_abs(r: PoseReport) -> float:
    return float(np.mean(np.abs(r.leg_forces)))


def table2_row(run: DatasetRun) -> tuple[float, float, float, np.ndarray]:
    """(avg % reduced, avg max % reduced, % improved, OPT times s) as the paper defines them.

    Reductions are over goals where both SIK and OPT are valid: 100 (1 - OPT/SIK) of the
    mean |leg force| and of the max |leg force|. % improved: of the goals where at least
    one is valid, those where OPT is valid and beats SIK's max force (or SIK is invalid).
    """
    both = [(s, o.report) for s, o in zip(run.sik, run.opt) if s.valid and o.report.valid]
    avg = (
        float(100 * np.mean([1 - _mean_abs(o) / _mean_abs(s) for s, o in both]))
        if both
        else float("nan")
    )
    mx = (
        float(100 * np.mean([1 - o.max_force / s.max_force for s, o in both]))
        if both
        else float("nan")
    )
    either = [(s, o.report) for s, o in zip(run.sik, run.opt) if s.valid or o.report.valid]
    better = sum(o.valid and (not s.valid or o.max_force < s.max_force) for s, o in either)
    improved = 100 * better / len(either) if either else float("nan")
    return avg, mx, improved, np.array([o.solve_time for o in run.opt])


def format_tables(runs: list[DatasetRun], config: AssemblerConfig, starts: int) -> str:
    n = len(runs[0].goals)
    lines = [
        f"Table 1: valid and force-valid poses, out of {n} goals per dataset "
        f"(paper: out of 10,000; % beside both)",
        "",
        "| Dataset | Solver | Valid | Force-valid | Valid % (paper) | Force-valid % (paper) |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for run in runs:
        rows = {
            "GEN": run.gen,
            "SIK": run.sik,
            "OPT": [r.report for r in run.opt],
            f"OPT x{starts} starts": [r.report for r in run.multi],
        }
        for solver, reports in rows.items():
            valid = sum(r.valid for r in reports)
            fvalid = sum(r.force_valid for r in reports)
            paper = PAPER_TABLE1[run.kind].get(solver)
            pv = f" ({paper[0] / 100:.2f})" if paper else ""
            pf = f" ({paper[1] / 100:.2f})" if paper else ""
            lines.append(
                f"| {run.kind.capitalize() if solver == 'GEN' else ''} | {solver} | "
                f"{valid} | {fvalid} | "
                f"{100 * valid / n:.2f}{pv} | {100 * fvalid / n:.2f}{pf} |"
            )
    lines += [
        "",
        "Table 2: OPT against SIK (paper's figures in brackets); OPT time per pose, one start",
        "",
        "| Dataset | Avg % reduced | Avg max % reduced | % improved | OPT time mean (paper) | "
        "median | p95 | max |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for run in runs:
        avg, mx, imp, t = table2_row(run)
        p = PAPER_TABLE2[run.kind]
        lines.append(
            f"| {run.kind.capitalize()} | {avg:.2f} ({p[0]}) | {mx:.2f} ({p[1]}) | "
            f"{imp:.1f} ({p[2]}) | "
            f"{1e3 * t.mean():.1f} ms ({p[3]} s) | {1e3 * np.median(t):.1f} ms | "
            f"{1e3 * np.percentile(t, 95):.1f} ms | {1e3 * t.max():.1f} ms |"
        )
    lines += [
        "",
        "Formulations side by side: same goals, same same-SP start, same process, "
        "one after the other",
        "",
        "| Dataset | Goals | Reduced median | Literal median | Ratio of medians | "
        "Ratio of means | "
        "Both optimal, same max force (1e-3 N) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for run in runs:
        if not run.literal_pairs:
            continue
        ours = np.array([a.solve_time for a, _ in run.literal_pairs])
        lit = np.array([b.solve_time for _, b in run.literal_pairs])
        agree = sum(
            a.status is b.status is OptStatus.OPTIMAL and abs(a.max_force - b.max_force) < 1e-3
            for a, b in run.literal_pairs
        )
        both = sum(a.status is b.status is OptStatus.OPTIMAL for a, b in run.literal_pairs)
        lines.append(
            f"| {run.kind.capitalize()} | {len(ours)} | {1e3 * np.median(ours):.1f} ms | "
            f"{1e3 * np.median(lit):.1f} ms | {np.median(lit) / np.median(ours):.2f} | "
            f"{lit.mean() / ours.mean():.2f} | {agree} of {both} |"
        )
    gaps = np.array([r.force_gap for run in runs for r in run.opt if r.report.valid])
    statuses: dict[str, int] = {}
    for run in runs:
        for r in run.opt:
            statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
    lines += [
        "",
        f"Numpy re-check: every OPT answer is the numpy core's evaluation of its plates; "
        f"max |IPOPT leg force - numpy statics| over valid answers = {np.nanmax(gaps):.2e} N.",
        f"OPT statuses (one start, all datasets): {statuses}.",
    ]
    return "\n".join(lines)


# --- plots ---------------------------------------------------------------------


def plot(runs: list[DatasetRun], config: AssemblerConfig, out_dir: Path) -> list[Path]:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fmax = config.force_max
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 4.6), squeeze=False)
    for ax, run in zip(axes[0], runs):
        for base, label, colour in ((run.gen, "GEN", "tab:grey"), (run.sik, "SIK", "tab:orange")):
            pts = np.array(
                [
                    (b.max_force, o.report.max_force)
                    for b, o in zip(base, run.opt)
                    if b.valid and o.report.valid
                ]
            )
            if len(pts):
                ax.scatter(
                    pts[:, 0],
                    pts[:, 1],
                    s=4,
                    alpha=0.5,
                    label=f"{label} ({len(pts)})",
                    color=colour,
                )
        top = max(ax.get_xlim()[1], ax.get_ylim()[1])
        ax.plot([0, top], [0, top], "k:", lw=0.8, label="equal")
        ax.axhline(fmax, color="tab:green", lw=0.8, label="f_max")
        ax.axvline(fmax, color="tab:green", lw=0.8)
        ax.set(
            xscale="log",
            yscale="log",
            title=f"{run.kind}: max |leg force|",
            xlabel="GEN / SIK max force (N)",
            ylabel="OPT max force (N)",
        )
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # log minor labels overlap
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.legend(fontsize=7, markerscale=3)
    fig.tight_layout()
    fig7 = out_dir / "fig7_max_force.png"
    fig.savefig(fig7, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 3.8), squeeze=False)
    for ax, run in zip(axes[0], runs):
        t = np.array([o.solve_time for o in run.opt]) * 1e3
        ax.hist(t, bins=np.geomspace(max(t.min(), 1.0), t.max() * 1.01, 40), color="tab:blue")
        ax.axvline(np.median(t), color="k", ls="--", lw=0.8, label=f"median {np.median(t):.1f} ms")
        ax.axvline(
            np.percentile(t, 95),
            color="tab:red",
            ls=":",
            lw=0.8,
            label=f"p95 {np.percentile(t, 95):.1f} ms",
        )
        ax.set(xscale="log", title=f"{run.kind}: OPT time per pose", xlabel="ms", ylabel="poses")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig8 = out_dir / "fig8_opt_time.png"
    fig.savefig(fig8, dpi=110)
    plt.close(fig)
    return [fig7, fig8]


def main(
    config: AssemblerConfig,
    n: int,
    seed: int,
    starts: int,
    workers: int,
    literal_n: int,
    out_dir: Path,
    data_dir: Path | None,
    command: str,
    scheduler: str | None = None,
) -> int:
    where = batch.parse_scheduler(scheduler, workers)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = []
    # one pool for every dataset: models built once per process
    with batch.connect(where) as cluster:
        for kind in KINDS:
            print(f"[bench] {kind}: {n} goals", file=sys.stderr)
            runs.append(run_dataset(config, kind, n, seed, starts, cluster, literal_n, data_dir))
    text = format_tables(runs, config, starts)
    header = (
        f"# assembler bench poses\n\nCommand: `{command}`\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; "
        f"OPT on {where.describe()}; wall time {time.perf_counter() - t0:.0f} s; "
        f"datasets seed {seed}, payload {config.payload_mass:g} kg, "
        f"f_max {config.force_max:g} N. Raw rows: "
        f"goals.jsonl.gz (one per dataset and goal: GEN, SIK, OPT, multi-start), literal.jsonl.gz "
        f"(reduced vs literal).\n"
    )
    report = header + "\n" + text + "\n"
    print(report)
    (out_dir / "tables.md").write_text(report)
    for name, rows_of in (("goals.jsonl.gz", goal_rows), ("literal.jsonl.gz", literal_rows)):
        with gzip.open(out_dir / name, "wt") as f:
            f.writelines(json.dumps(row) + "\n" for run in runs for row in rows_of(run))
    for path in plot(runs, config, out_dir):
        print(f"[bench] wrote {path}", file=sys.stderr)
    return 0
