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
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.bench.poses import KINDS, load_or_generate
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.kinematics import kinematic_violations
from assembler_ros.core.methods import Method
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.core.trajectory import PathMetrics
from assembler_ros.core.transforms import taa_to_transform

#: Paper Table 3 (1,000 pairs): % behaved, % force-valid, avg time (s).
PAPER_TABLE3 = {
    "uniform": {"trust": (100, 100, 15.06), "naive": (1.0, 78.5, 7.79)},
    "extreme": {"trust": (99.9, 100, 15.35), "naive": (1.3, 75.1, 8.34)},
    "repeated": {"trust": (99.8, 100, 22.20), "naive": (0.3, 19.7, 9.08)},
}
METHODS = (Method.TRUST.value, Method.NAIVE.value)


@dataclasses.dataclass(frozen=True)
class PairOutcome:
    """One plan, reduced to what the tables need (small enough to pass between processes)."""

    status: str
    reason: str
    time: float  # s, planning + both endpoints' OPT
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


def run_dataset(
    config: AssemblerConfig,
    kind: str,
    n: int,
    seed: int,
    cluster: batch.Cluster,
    data_dir: Path | None,
):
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
    by_method: dict[str, list[PairOutcome]] = {}
    for (a, b, m), o in zip(jobs, outcomes):
        by_method.setdefault(m, []).append(
            dataclasses.replace(o, time=o.time + opt_time[a] + opt_time[b])
        )
    return by_method


def _pct(flags) -> float:
    flags = list(flags)
    return 100.0 * sum(flags) / len(flags)


def format_table(results: dict[str, dict[str, list[PairOutcome]]]) -> str:
    lines = [
        "Table 3: trust region vs naive, % of all pairs (paper's figures in brackets); "
        "'planned' counts the planner's poses as the paper does, 'every waypoint' the dense path",
        "",
        "| Dataset | Method | Pairs | OK | % behaved, planned (paper) | "
        "% force-valid, planned (paper) | % behaved, every waypoint | "
        "% force-valid, every waypoint | time mean (paper) | median | p95 | "
        "mislabelled waypoints |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for kind, by_method in results.items():
        for method in METHODS:
            outs = by_method[method]
            ok = [o for o in outs if o.status == "ok"]
            t = np.array([o.time for o in outs])
            paper = PAPER_TABLE3[kind][method]
            planned_behaved = _pct(
                o.status == "ok" and o.planned is not None and o.planned.behaved for o in outs
            )
            planned_force_valid = _pct(
                o.status == "ok" and o.planned is not None and o.planned.force_valid for o in outs
            )
            executed_behaved = _pct(
                o.status == "ok" and o.executed is not None and o.executed.behaved for o in outs
            )
            executed_force_valid = _pct(
                o.status == "ok" and o.executed is not None and o.executed.force_valid
                for o in outs
            )
            lines.append(
                f"| {kind.capitalize() if method == 'trust' else ''} | {method} | "
                f"{len(outs)} | {len(ok)} | "
                f"{planned_behaved:.1f} ({paper[0]}) | {planned_force_valid:.1f} ({paper[1]}) | "
                f"{executed_behaved:.1f} | {executed_force_valid:.1f} | "
                f"{t.mean():.2f} s ({paper[2]} s) | {np.median(t):.2f} s | "
                f"{np.percentile(t, 95):.2f} s | "
                f"{sum(o.mislabelled for o in outs)} |"
            )
    lines += ["", "Failures by status, and the paths:", ""]
    for kind, by_method in results.items():
        for method in METHODS:
            outs = by_method[method]
            statuses: dict[str, int] = {}
            for o in outs:
                statuses[o.status] = statuses.get(o.status, 0) + 1
            ok = [o for o in outs if o.status == "ok"]
            wp = np.array([o.waypoints for o in ok]) if ok else np.zeros(1)
            dur = np.array([o.duration for o in ok]) if ok else np.zeros(1)
            lines.append(
                f"- {kind} {method}: {statuses}; waypoints median {np.median(wp):.0f} "
                f"(max {wp.max():.0f}); timed duration median {np.median(dur):.1f} s"
            )
    return "\n".join(lines)


def plot(
    results: dict[str, dict[str, list[PairOutcome]]], config: AssemblerConfig, out_dir: Path
) -> list[Path]:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name, field, label in (
        ("fig10_max_force.png", "max_force", "max |leg force| (N)"),
        ("fig11_energy.png", "energy", "motion energy (J)"),
    ):
        fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 4.6), squeeze=False)
        for ax, (kind, by_method) in zip(axes[0], results.items()):
            pts = np.array(
                [
                    (getattr(n.executed, field), getattr(t.executed, field))
                    for t, n in zip(by_method["trust"], by_method["naive"])
                    if t.status == "ok" and n.status == "ok"
                ]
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
                ax.axhline(config.force_max, color="tab:green", lw=0.8, label="f_max")
                ax.axvline(config.force_max, color="tab:green", lw=0.8)
            scale = "log" if len(pts) and np.all(pts > 0) else "linear"  # a zero energy has no log
            ax.set(
                xscale=scale,
                yscale=scale,
                title=f"{kind}: {label}",
                xlabel=f"naive {label}",
                ylabel=f"trust region {label}",
            )
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.legend(fontsize=7, markerscale=3)
        fig.tight_layout()
        out = out_dir / name
        fig.savefig(out, dpi=110)
        plt.close(fig)
        paths.append(out)
    return paths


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
    t0 = time.perf_counter()
    results = {}
    # one pool for every dataset: models built once per process
    with batch.connect(where) as cluster:
        for kind in KINDS:
            print(f"[bench] {kind}: {n} pairs x {len(METHODS)} methods", file=sys.stderr)
            results[kind] = run_dataset(config, kind, n, seed, cluster, data_dir)
    header = (
        f"# assembler bench trajectories\n\nCommand: `{command}`\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; "
        f"{where.describe()}; wall time {time.perf_counter() - t0:.0f} s; datasets seed {seed}, "
        f"payload {config.payload_mass:g} kg, f_max {config.force_max:g} N; trust region "
        f"{PlanSettings().trust}.\n"
    )
    report = header + "\n" + format_table(results) + "\n"
    print(report)
    (out_dir / "table3.md").write_text(report)
    for path in plot(results, config, out_dir):
        print(f"[bench] wrote {path}", file=sys.stderr)
    return 0
