"""``assembler bench trajectories``: the paper's Table 3 and Figures 10-11.

For each dataset (Uniform, Extreme, Repeated; n poses), consecutive records make n
start/goal pairs (k, k + 1 mod n). Every pose is optimised once with OPT (the endpoint
settings of the planner); each pair is then planned with the trust-region and the naive
method. A plan's time is its own planning time plus the OPT times of its two endpoints,
as the paper's times include them. Percentages count every pair (a failed plan is
neither behaved nor force-valid). Every waypoint of every plan is re-checked with the
numpy core here, independently of the planner.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.bench import raw
from assembler_ros.bench.poses import KINDS, load_or_generate
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.kinematics import kinematic_violations
from assembler_ros.core.methods import Method
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.core.trajectory import PathMetrics
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.plotting import draw_factor_share, factor_axes, log_ticks

#: Paper Table 3 (1,000 pairs): % behaved, % force-valid, avg time (s).
PAPER_TABLE3 = {
    "uniform": {"trust": (100, 100, 15.06), "naive": (1.0, 78.5, 7.79)},
    "extreme": {"trust": (99.9, 100, 15.35), "naive": (1.3, 75.1, 8.34)},
    "repeated": {"trust": (99.8, 100, 22.20), "naive": (0.3, 19.7, 9.08)},
}
METHODS = (Method.TRUST.value, Method.NAIVE.value)
PAPER_N = 1000  # pairs per dataset behind the paper's Table 3
#: Targets of the executed-path bound: % of pairs within it, planned-pose behaved % of the
#: committed run before the bound (per dataset), trust-region time p50 (s).
TARGET_BOUNDED = 95.0
TARGET_PLANNED = {"uniform": 100.0, "extreme": 99.8, "repeated": 99.4}
TARGET_SOURCE = "commit 9390589"
TARGET_TIME = 0.4


@dataclasses.dataclass(frozen=True)
class PairOutcome:
    """One plan, reduced to what the tables need (small enough to pass between processes)."""

    status: str
    reason: str
    time: float  # s, planning (the row adds both endpoints' OPT)
    planned: PathMetrics | None  # over the planner's poses (the paper's counting)
    executed: PathMetrics | None  # over every waypoint
    waypoints: int
    mislabelled: int  # waypoints of an ok plan that the independent re-check finds invalid
    duration: float  # s, the timed trajectory


def _recheck(config: AssemblerConfig, result, goal: np.ndarray) -> int:
    """Waypoints the numpy core finds invalid in a plan that claims a valid path."""
    if result.status is not PlanStatus.OK:
        return 0
    reports = result.path.reports
    T_goal = taa_to_transform(goal)
    return sum(
        bool(
            kinematic_violations(config, r.T_base_plate, T_goal if k == len(reports) - 1 else None)
        )
        for k, r in enumerate(reports)
    )


def _plan_pair(
    config: AssemblerConfig, job: tuple[np.ndarray, np.ndarray, np.ndarray, str]
) -> PairOutcome:
    """A batch task: (goal (6,), start plates, goal plates (N + 1, 4, 4), method) -> the
    plan's outcome."""
    goal, start, goal_plates, method = job
    result = plan(config, goal, start, PlanSettings(method=method), goal_plates=goal_plates)
    return PairOutcome(
        result.status.value,
        result.reason,
        result.planning_time,
        result.planned_metrics,
        result.metrics,
        0 if result.path is None else len(result.path.reports),
        _recheck(config, result, goal),
        0.0 if result.timing is None else result.timing.duration,
    )


def _row(kind: str, a: int, b: int, method: str, o: PairOutcome, ends_time: float) -> dict:
    """One plan's raw row (times s, forces N, energy J)."""
    return {
        "dataset": kind,
        "start": a,
        "goal": b,
        "method": method,
        "status": o.status,
        "reason": o.reason,
        "time": o.time + ends_time,
        "planning_time": o.time,
        "waypoints": o.waypoints,
        "mislabelled": o.mislabelled,
        "duration": o.duration,
        "planned": None if o.planned is None else dataclasses.asdict(o.planned),
        "executed": None if o.executed is None else dataclasses.asdict(o.executed),
    }


def run_dataset(
    config: AssemblerConfig,
    kind: str,
    n: int,
    seed: int,
    cluster: batch.Cluster,
    data_dir: Path | None,
) -> list[dict]:
    """The raw rows of one dataset: one per pair and method."""
    goals, _ = load_or_generate(config, kind, n, seed, data_dir)
    settings = PlanSettings()
    requests = [
        PoseRequest(g, options=OptOptions(cosine_margin=settings.trust.cosine_margin))
        for g in goals
    ]
    with tqdm(total=n, desc=f"{kind} endpoints", file=sys.stderr, leave=False) as bar:
        ends = batch.run_ordered(cluster, solve, config, requests, bar)
    stacks = [e.report.T_base_plate for e in ends]
    opt_time = np.array([e.solve_time for e in ends])
    jobs = [(k, (k + 1) % n, m) for m in METHODS for k in range(n)]
    with tqdm(total=len(jobs), desc=f"{kind} plans", file=sys.stderr, leave=False) as bar:
        outcomes = batch.run_ordered(
            cluster,
            _plan_pair,
            config,
            [(goals[b], stacks[a], stacks[b], m) for a, b, m in jobs],
            bar,
        )
    return [
        _row(kind, a, b, m, o, float(opt_time[a] + opt_time[b]))
        for (a, b, m), o in zip(jobs, outcomes)
    ]


def _grouped(rows: list[dict]) -> dict[str, dict[str, list[dict]]]:
    out: dict[str, dict[str, list[dict]]] = {}
    for r in rows:
        out.setdefault(r["dataset"], {m: [] for m in METHODS})[r["method"]].append(r)
    return {k: out[k] for k in KINDS if k in out}


def _pct(flags) -> float:
    flags = list(flags)
    return 100.0 * sum(flags) / len(flags)


def _flag(r: dict, counted: str, name: str) -> bool:
    """``name`` (behaved / force_valid) of an ok plan, counted over ``counted``
    (planned / executed); a failed plan has neither."""
    return r["status"] == "ok" and r[counted] is not None and bool(r[counted][name])


def _ok_pairs(by_method: dict[str, list[dict]]) -> list[tuple[dict, dict]]:
    """(trust, naive) rows of the pairs both methods planned."""
    return [
        (t, n)
        for t, n in zip(by_method["trust"], by_method["naive"])
        if t["status"] == "ok" and n["status"] == "ok"
    ]


def _median_max(a: np.ndarray) -> str:
    """'median | max' cells, n/a without a value."""
    return f"{np.median(a):.2f} | {a.max():.2f}" if len(a) else "n/a | n/a"


def format_table(meta: dict, rows: list[dict]) -> str:
    """The whole table3.md, from the run's facts and its raw rows alone."""
    n = meta["n"]
    lines = [
        "# assembler bench trajectories",
        "",
        f"Command: `{meta['command']}`",
        "",
        f"{meta['machine']} {meta['where']}; wall time {meta['wall_time_s']:.0f} s; datasets "
        f"seed {meta['seed']}, payload {meta['payload_kg']:g} kg, f_max {meta['force_max_n']:g} "
        f"N; trust region {meta['trust']}. Raw rows: pairs.jsonl.gz (one per dataset, pair "
        f"and method); run.json (this header). Rebuild: `assembler bench report <this folder>`.",
        "",
        "Table 3: trust region vs naive, % of all pairs (paper's figures in brackets; 'matches': "
        f"within the 95 % two-sample binomial interval, n = {n} here and {PAPER_N} there, else "
        "the difference in points +- that half-width); 'planned' counts the planner's poses "
        "as the paper does, 'every waypoint' the dense path; 'per leg' reads 5.3's 'maximum "
        "leg forces mid-motion do not exceed' those at the ends per leg, not as the max over "
        "all legs",
        "",
        "| Dataset | Method | Pairs | OK | % behaved, planned (paper) | matches | "
        "% force-valid, planned (paper) | matches | % behaved per leg, planned | matches | "
        "% force-valid per leg, planned | matches | % behaved, every waypoint | "
        "% force-valid, every waypoint | time mean (paper) | median | p95 | "
        "mislabelled waypoints |",
        "| --- | --- | ---: | ---: | ---: | --- | ---: | --- | ---: | --- | ---: | --- | ---: | "
        "---: | ---: | ---: | ---: | ---: |",
    ]
    grouped = _grouped(rows)
    for kind, by_method in grouped.items():
        for method in METHODS:
            rs = by_method[method]
            t = np.array([r["time"] for r in rs])
            paper = PAPER_TABLE3[kind][method]
            cells = []
            for name, p in (
                ("behaved", paper[0]),
                ("force_valid", paper[1]),
                ("behaved_per_leg", paper[0]),
                ("force_valid_per_leg", paper[1]),
            ):
                k = sum(_flag(r, "planned", name) for r in rs)
                cells.append(
                    f"{100 * k / len(rs):.1f}{f' ({p})' if '_per_leg' not in name else ''} | "
                    f"{raw.share_verdict(k, len(rs), p, PAPER_N)}"
                )
            lines.append(
                f"| {kind.capitalize() if method == 'trust' else ''} | {method} | "
                f"{len(rs)} | {sum(r['status'] == 'ok' for r in rs)} | {' | '.join(cells)} | "
                f"{_pct(_flag(r, 'executed', 'behaved') for r in rs):.1f} | "
                f"{_pct(_flag(r, 'executed', 'force_valid') for r in rs):.1f} | "
                f"{t.mean():.2f} s ({paper[2]} s) | {np.median(t):.2f} s | "
                f"{np.percentile(t, 95):.2f} s | {sum(r['mislabelled'] for r in rs)} |"
            )
    lines += [
        "",
        "Times: trust / naive, the ratio of the means (paper: 'the naive approach solves "
        "roughly twice as quickly'; its Table 3 ratio is 1.93 / 1.84 / 2.44):",
        "",
    ]
    for kind, by_method in grouped.items():
        trust, naive = (np.mean([r["time"] for r in by_method[m]]) for m in METHODS)
        plan_t, plan_n = (np.mean([r["planning_time"] for r in by_method[m]]) for m in METHODS)
        ends = np.mean([r["time"] - r["planning_time"] for r in by_method["naive"]])
        lines.append(
            f"- {kind}: {trust / naive:.2f} (means: both endpoints' OPT {ends:.3f} s; planning "
            f"{plan_t:.3f} s trust, {plan_n:.3f} s naive)"
        )
    lines += [
        "",
        "Figures 10 and 11, panel B (over pairs both methods planned, every waypoint): the "
        "max-force improvement factor naive / trust and the extra-energy factor trust / naive. "
        "Paper: 'maximum-force improvements as high as a factor of 5', energies 'exceeding the "
        "more direct motions by as much as a factor of 7', trust's max force above its "
        "endpoints' 'in 0.1 % of cases'.",
        "",
        "| Dataset | Pairs | force factor median | largest | energy factor median | largest | "
        "trust mid-path above its endpoints, planned | every waypoint |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for kind, by_method in grouped.items():
        pairs = _ok_pairs(by_method)
        force = np.array(
            [n["executed"]["max_force"] / t["executed"]["max_force"] for t, n in pairs]
        )
        energy = np.array(
            [
                t["executed"]["energy"] / n["executed"]["energy"]
                for t, n in pairs
                if n["executed"]["energy"] > 0
            ]
        )
        above = [
            _pct(
                r["status"] == "ok" and not _flag(r, counted, "behaved")
                for r in by_method["trust"]
            )
            for counted in ("planned", "executed")
        ]
        lines.append(
            f"| {kind.capitalize()} | {len(pairs)} | {_median_max(force)} | "
            f"{_median_max(energy)} | {above[0]:.1f} % | {above[1]:.1f} % |"
        )
    if meta.get("path_force_tol") is not None:
        lines += _bound_section(meta, grouped)
    lines += ["", "Failures by status, and the paths:", ""]
    for kind, by_method in grouped.items():
        for method in METHODS:
            rs = by_method[method]
            statuses: dict[str, int] = {}
            for r in rs:
                statuses[r["status"]] = statuses.get(r["status"], 0) + 1
            ok = [r for r in rs if r["status"] == "ok"]
            wp = np.array([r["waypoints"] for r in ok]) if ok else np.zeros(1)
            dur = np.array([r["duration"] for r in ok]) if ok else np.zeros(1)
            lines.append(
                f"- {kind} {method}: {statuses}; waypoints median {np.median(wp):.0f} "
                f"(max {wp.max():.0f}); timed duration median {np.median(dur):.1f} s"
            )
    return "\n".join(lines) + "\n"


def _met(ok: bool) -> str:
    return "met" if ok else "MISSED"


def _bound_section(meta: dict, grouped: dict[str, dict[str, list[dict]]]) -> list[str]:
    """The trust region's dense-path force bound against its targets, per dataset."""
    tol = meta["path_force_tol"]
    lines = [
        "",
        f"The executed path (trust region, every dense waypoint) against the bound: max "
        f"|force| within the endpoints' max + {tol:g} N. Targets: that for >= "
        f"{TARGET_BOUNDED:g} % of pairs; force-valid at every waypoint wherever both endpoints "
        f"are; planned-pose behaved no lower than before the bound ({TARGET_SOURCE}); "
        f"time p50 <= {TARGET_TIME:g} s (endpoints' OPT included). Over: mid-path max minus "
        "the endpoints' max, over the ok plans; fallback: plans where no path within the bound "
        "was found and the unbounded Algorithm 1 path was returned.",
        "",
        "| Dataset | Pairs | % within the bound | target | force-valid where both ends are | "
        "target | % behaved, planned (before) | target | time p50 | target | over median | "
        "p90 | max | fallback |",
        "| --- | ---: | ---: | --- | ---: | --- | ---: | --- | ---: | --- | ---: | ---: | "
        "---: | ---: |",
    ]
    for kind, by_method in grouped.items():
        rs = by_method[Method.TRUST.value]
        ok = [r for r in rs if r["status"] == "ok" and r["executed"] is not None]
        over = np.array(
            [r["executed"]["max_force_mid"] - r["executed"]["max_force_ends"] for r in ok]
        )
        within = 100.0 * sum(o <= tol for o in over) / len(rs)
        both = [
            r
            for r in rs
            if r["executed"] is not None and r["executed"]["max_force_ends"] <= meta["force_max_n"]
        ]
        valid = sum(_flag(r, "executed", "force_valid") for r in both)
        planned = _pct(_flag(r, "planned", "behaved") for r in rs)
        p50 = float(np.median([r["time"] for r in rs]))
        q = (
            f"{np.median(over):.2f} | {np.percentile(over, 90):.2f} | {over.max():.2f}"
            if len(over)
            else "n/a | n/a | n/a"
        )
        lines.append(
            f"| {kind.capitalize()} | {len(rs)} | {within:.1f} | "
            f"{_met(within >= TARGET_BOUNDED)} | {valid} / {len(both)} | "
            f"{_met(valid == len(both))} | {planned:.1f} ({TARGET_PLANNED[kind]}) | "
            f"{_met(planned >= TARGET_PLANNED[kind])} | {p50:.3f} s | "
            f"{_met(p50 <= TARGET_TIME)} | {q} | "
            f"{sum('no path within' in r['reason'] for r in rs)} |"
        )
    return lines


def plot(rows: list[dict], force_max: float, out_dir: Path) -> list[Path]:
    """Figures 10 (max force) and 11 (motion energy): A, trust against naive per pair;
    B, the share of pairs whose factor is at least x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grouped = _grouped(rows)
    paths = []
    for name, field, label, factor_label in (
        ("fig10_max_force.png", "max_force", "max |leg force| (N)", "naive / trust max force"),
        ("fig11_energy.png", "energy", "motion energy (J)", "trust / naive energy"),
    ):
        fig, axes = plt.subplots(2, len(grouped), figsize=(5 * len(grouped), 9), squeeze=False)
        for col, (kind, by_method) in enumerate(grouped.items()):
            ax, bx = axes[0, col], axes[1, col]
            pts = np.array(
                [(n["executed"][field], t["executed"][field]) for t, n in _ok_pairs(by_method)]
            )
            if len(pts):
                ax.scatter(
                    pts[:, 0],
                    pts[:, 1],
                    s=4,
                    alpha=0.5,
                    color="tab:purple",
                    label=f"pairs ({len(pts)})",
                )
                top = pts.max() * 1.05
                ax.plot([0, top], [0, top], "k:", lw=0.8, label="equal")
            if field == "max_force":
                ax.axhline(force_max, color="tab:green", lw=0.8, label="f_max")
                ax.axvline(force_max, color="tab:green", lw=0.8)
            scale = "log" if len(pts) and np.all(pts > 0) else "linear"  # a zero energy has no log
            ax.set(
                xscale=scale,
                yscale=scale,
                title=f"(A) {kind}: {label}",
                xlabel=f"naive {label}",
                ylabel=f"trust region {label}",
            )
            if scale == "log":
                log_ticks(ax.xaxis)
                log_ticks(ax.yaxis)
            ax.legend(fontsize=7, markerscale=3)
            both = pts[np.all(pts > 0, axis=1)] if len(pts) else pts
            if len(both):
                f = both[:, 0] / both[:, 1] if field == "max_force" else both[:, 1] / both[:, 0]
                draw_factor_share(bx, f, "pairs", "tab:purple")
            factor_axes(
                bx, f"(B) {kind}: {factor_label}", factor_label, "pairs", 1.0, "factor 1 (equal)"
            )
        fig.tight_layout()
        out = out_dir / name
        fig.savefig(out, dpi=110)
        plt.close(fig)
        paths.append(out)
    return paths


PAIRS_FILE = "pairs.jsonl.gz"
TABLE_FILE = "table3.md"


def report(out_dir: Path, figures_dir: Path) -> tuple[str, list[Path]]:
    """Rebuild: table3.md's text from run.json and pairs.jsonl.gz alone; Figures 10 and 11
    drawn into ``figures_dir``."""
    meta = raw.open_results(out_dir, figures_dir)
    rows = raw.read_rows(out_dir / PAIRS_FILE)
    return format_table(meta, rows), plot(rows, meta["force_max_n"], figures_dir)


def main(
    config: AssemblerConfig,
    n: int,
    seed: int,
    workers: int,
    out_dir: Path,
    data_dir: Path | None,
    command: str,
    scheduler: str | None = None,
) -> int:
    where = batch.parse_scheduler(scheduler, workers)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = raw.started()
    rows = []
    # one pool for every dataset: models built once per process
    with batch.connect(where) as cluster:
        for kind in KINDS:
            print(f"[bench] {kind}: {n} pairs x {len(METHODS)} methods", file=sys.stderr)
            rows += run_dataset(config, kind, n, seed, cluster, data_dir)
    meta = raw.run_meta(
        "trajectories",
        command,
        where.describe(),
        start,
        config,
        n=n,
        seed=seed,
        trust=str(PlanSettings().trust),
        path_force_tol=PlanSettings().trust.path_force_tol,
    )
    raw.write_meta(out_dir, meta)
    raw.write_rows(out_dir / PAIRS_FILE, rows)
    raw.write_table(
        out_dir / TABLE_FILE, format_table(meta, rows), plot(rows, config.force_max, out_dir)
    )
    return 0
