"""``assembler bench poses``: the paper's Tables 1-2 and Figures 7-8 on our datasets.

For each dataset (Uniform, Extreme, Repeated; n goals each): the generated stack (GEN),
SIK, and OPT from the same-SP start (one start), then multi-start OPT on the goals that
one start left over f_max; the paper-literal formulation side by side with ours on the
first goals; tables printed in the paper's layout beside the paper's numbers, and PNG
plots. Times are wall-clock per solve, measured inside the worker that ran it.

The one-start OPT also runs on an interpreter-only build (CasADi's SX virtual machine in
place of the compiled NLP library, :mod:`compiled`) in the same worker, right before or
after the compiled solve of the same goal: how much the library saves, and whether the
compiled build meets issue 13's time targets.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.bench import raw
from assembler_ros.core import compiled, datasets
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.multistart import PoseRequest, best_of, solve
from assembler_ros.core.opt import OptResult, optimise
from assembler_ros.core.pose_document import plates_from_document
from assembler_ros.core.same_sp import same_sp_init
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.plotting import draw_factor_share, factor_axes, log_ticks

KINDS = ("uniform", "extreme", "repeated")
#: Paper Table 1 (out of 10,000): (valid, force-valid) per dataset and solver.
PAPER_TABLE1 = {
    "uniform": {"GEN": (10000, 627), "SIK": (9048, 4416), "OPT": (10000, 9895)},
    "extreme": {"GEN": (10000, 323), "SIK": (8905, 3459), "OPT": (10000, 9903)},
    "repeated": {"GEN": (10000, 1479), "SIK": (2191, 187), "OPT": (10000, 8317)},
}
#: Paper Table 2: avg % reduced, avg max % reduced, % improved, avg OPT time (s).
#: The end-effector goal's constraints (kinematics.end_effector_error)
EE_CONSTRAINTS = {"end_effector_position", "end_effector_rotation"}
PAPER_N = 10_000  # goals per dataset behind the paper's Tables 1-2
PAPER_TABLE2 = {
    "uniform": (34.03, 57.4, 100, 1.15),
    "extreme": (33.85, 58.51, 100, 1.18),
    "repeated": (37.81, 64.67, 100, 1.19),
}
SAME_OPTIMUM = 1e-3  # N: two builds' answers agree with equal statuses and max forces to this
TARGET_P50 = 0.010  # s: OPT time targets for the compiled build, per dataset
TARGET_P95 = 0.020
#: one-start OPT force-valid % per dataset that the speed work must keep (our 10,000-goal run)
TARGET_FORCE_VALID = {"uniform": 99.7, "extreme": 99.0, "repeated": 84.0}


@dataclasses.dataclass(frozen=True)
class DatasetRun:
    kind: str
    goals: list[np.ndarray]
    gen: list[PoseReport]
    sik: list[PoseReport]
    opt: list[OptResult]
    multi: list[OptResult]  # best of the single start and the extra starts
    literal_pairs: list[tuple[OptResult, OptResult]]  # (ours, literal) on the same goals
    # the one-start OPT on the interpreter-only build, and whether opt's ran on the library
    # (None: not run)
    interpreter: list[tuple[OptResult, bool]] | None = None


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


@functools.lru_cache(maxsize=4)
def _interpreter_twin(config: AssemblerConfig) -> AssemblerConfig:
    """A copy of ``config``: models and solvers of its own (configs hash by identity)."""
    return config.replace()


@contextlib.contextmanager
def _interpreted():
    """Every solver built inside runs on CasADi's interpreter. The twin's solvers are built
    lazily (one per iteration limit the refinement asks for), so its solves run inside."""
    before = os.environ.get(compiled.COMPILE_ENV)
    os.environ[compiled.COMPILE_ENV] = "0"
    try:
        yield
    finally:
        if before is None:
            del os.environ[compiled.COMPILE_ENV]
        else:
            os.environ[compiled.COMPILE_ENV] = before


def solve_both(
    config: AssemblerConfig, item: tuple[PoseRequest, bool]
) -> tuple[OptResult, OptResult, bool]:
    """A batch task: (compiled, interpreter-only, whether the compiled one ran on the
    library) OPT results of one request, solved one after the other in this process,
    the interpreter first when ``item[1]``."""
    request, interpreter_first = item
    twin = _interpreter_twin(config)

    def on_interpreter() -> OptResult:
        with _interpreted():
            return solve(twin, request)

    if interpreter_first:
        slow = on_interpreter()
        fast = solve(config, request)
    else:
        fast = solve(config, request)
        slow = on_interpreter()
    # a library that failed to build or load falls back to the interpreter, with a warning
    return fast, slow, compiled.unavailable() is None and not compiled.failures()


def run_dataset(
    config: AssemblerConfig,
    kind: str,
    n: int,
    seed: int,
    starts: int,
    cluster: batch.Cluster,
    literal_n: int,
    data_dir: Path | None,
    interpreter: bool = True,
) -> DatasetRun:
    goals, gen = load_or_generate(config, kind, n, seed, data_dir)
    sik = []
    for g in tqdm(goals, desc=f"{kind} SIK", file=sys.stderr, leave=False):
        sik.append(evaluate(config, sik_init(config, g).T_base_plate, taa_to_transform(g)))
    interpreted = None
    if interpreter:  # compiled first on even goals, the interpreter first on odd ones
        items = [(PoseRequest(g), k % 2 == 1) for k, g in enumerate(goals)]
        bar = _bar(len(items), f"{kind} OPT, compiled and interpreter")
        try:
            both = batch.run_ordered(cluster, solve_both, config, items, bar)
        finally:
            bar.close()
        opt = [fast for fast, _, _ in both]
        interpreted = [(slow, library) for _, slow, library in both]
    else:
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
    return DatasetRun(kind, goals, gen, sik, opt, multi, pairs, interpreted)


# --- raw rows ----------------------------------------------------------------


def _report_row(r: PoseReport) -> dict:
    return {
        "valid": bool(r.valid),
        "force_valid": bool(r.force_valid),
        "max_force": float(r.max_force),
        "mean_abs_force": float(np.mean(np.abs(r.leg_forces))),
        "sp_max_force": np.max(np.abs(r.leg_forces), axis=1).tolist(),
        "violations": sorted({v.constraint for v in r.violations}),
    }


def _opt_row(r: OptResult) -> dict:
    return {
        "status": r.status.value,
        "solve_time": r.solve_time,
        "force_gap": float(r.force_gap) if np.isfinite(r.force_gap) else None,
        **_report_row(r.report),
    }


def _same_optimum(a: OptResult, b: OptResult) -> bool:
    return a.status == b.status and abs(a.max_force - b.max_force) <= SAME_OPTIMUM


def _interpreter_row(compiled_result: OptResult, r: OptResult, library: bool) -> dict:
    return {
        "status": r.status.value,
        "solve_time": r.solve_time,
        "max_force": float(r.max_force),
        "same_optimum": bool(_same_optimum(compiled_result, r)),
        "compiled_library": bool(library),  # the compiled arm ran on the library
    }


def goal_rows(run: DatasetRun) -> list[dict]:
    """One row per goal: everything Tables 1-2 and Figures 7-8 are computed from (forces N:
    max, mean and per-SP max of |leg force|; times s), and the interpreter-only OPT."""
    rows = [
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
    if run.interpreter is not None:
        for row, opt, (slow, library) in zip(rows, run.opt, run.interpreter):
            row["opt_interpreter"] = _interpreter_row(opt, slow, library)
    return rows


def literal_rows(run: DatasetRun) -> list[dict]:
    """One row per goal of the literal-vs-reduced comparison."""
    return [
        {"dataset": run.kind, "index": k, "reduced": _opt_row(ours), "literal": _opt_row(lit)}
        for k, (ours, lit) in enumerate(run.literal_pairs)
    ]


def _by_dataset(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {k: [] for k in KINDS}
    for r in rows:
        out[r["dataset"]].append(r)
    return {k: v for k, v in out.items() if v}


# --- tables ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Reduction:
    """Mean over goals of 100 (1 - OPT / SIK) for one force measure; sd of the per-goal
    values (for the sampling error); None without a goal where both are valid."""

    mean: float
    sd: float
    n: int

    @classmethod
    def of(cls, values: list[float]) -> "Reduction":
        a = 100 * np.array(values)
        return cls(float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0, len(a))


@dataclasses.dataclass(frozen=True)
class Table2Row:
    """Paper Table 2 for one dataset. Reductions are over goals where SIK and OPT are both
    valid, of three force measures: ``mean_abs`` the mean |leg force| over the 24 legs (our
    reading of "Avg % reduced"), ``sp_max`` the mean over the SPs of each SP's max |leg
    force| (the other reading the text admits), ``max`` the max |leg force|. improved: % of
    the goals where at least one is valid on which OPT is valid and beats SIK's max force
    (or SIK is invalid). opt_time: (n,) s, one start."""

    mean_abs: Reduction | None
    sp_max: Reduction | None
    max: Reduction | None
    improved: float
    opt_time: np.ndarray


def table2_row(rows: list[dict]) -> Table2Row:
    both = [(r["sik"], r["opt"]) for r in rows if r["sik"]["valid"] and r["opt"]["valid"]]

    def reduction(measure) -> Reduction | None:
        if not both or any(measure(s) is None for s, _ in both):
            return None
        return Reduction.of([1 - measure(o) / measure(s) for s, o in both])

    either = [(r["sik"], r["opt"]) for r in rows if r["sik"]["valid"] or r["opt"]["valid"]]
    better = sum(
        o["valid"] and (not s["valid"] or o["max_force"] < s["max_force"]) for s, o in either
    )
    return Table2Row(
        reduction(lambda r: r["mean_abs_force"]),
        reduction(lambda r: float(np.mean(r["sp_max_force"])) if "sp_max_force" in r else None),
        reduction(lambda r: r["max_force"]),
        100 * better / len(either) if either else float("nan"),
        np.array([r["opt"]["solve_time"] for r in rows]),
    )


def _forgiven(report_row: dict) -> bool:
    """Valid, or invalid only by missing the end-effector goal (forces aside)."""
    missed = {x for x in report_row["violations"] if x != "leg_force"}
    return bool(report_row["valid"]) or missed <= EE_CONSTRAINTS


def _reduced(red: Reduction | None, paper: float) -> tuple[str, str]:
    """(value cell, matches-the-paper cell); n/a for both without a goal to compare."""
    if red is None:
        return "n/a", "n/a"
    return f"{red.mean:.2f}", raw.mean_verdict(red.mean, red.sd, red.n, paper, PAPER_N)


def _beside(value: str, paper: float) -> str:
    """A value cell with the paper's figure in brackets (none beside n/a)."""
    return value if value == "n/a" else f"{value} ({paper})"


def factor_stats(rows: list[dict], base: str) -> tuple[int, float, float, float]:
    """Figure 7B's statistics: over goals where ``base`` (gen / sik) and OPT are valid, the
    count, the % with a max-force improvement factor (base / OPT) of at least 2, the
    median and the largest factor."""
    f = np.array(
        [
            r[base]["max_force"] / r["opt"]["max_force"]
            for r in rows
            if r[base]["valid"] and r["opt"]["valid"]
        ]
    )
    if not len(f):
        return 0, float("nan"), float("nan"), float("nan")
    return len(f), float(100 * np.mean(f >= 2)), float(np.median(f)), float(f.max())


def _target(value: float, target: float) -> str:
    return "met" if value <= target else "MISSED"


def interpreter_lines(rows: list[dict]) -> list[str]:
    """The compiled-vs-interpreter section of tables.md; none for rows without the
    interpreter arm (older runs)."""
    if not rows or not all("opt_interpreter" in r for r in rows):
        return []
    lines = [
        "",
        "OPT on the compiled NLP library against CasADi's interpreter "
        f"({compiled.COMPILE_ENV}=0): same goals, same same-SP start, one start, same worker "
        "process, one build right after the other (compiled first on even goals, the "
        "interpreter first on odd ones); times as in Table 2. Targets for the compiled build: "
        f"p50 <= {1e3 * TARGET_P50:g} ms, p95 <= {1e3 * TARGET_P95:g} ms, keeping one-start "
        "OPT force-valid at least where it was before the speed work (in brackets). Same "
        f"optimum: equal statuses and max |leg force| within {SAME_OPTIMUM:g} N.",
        "",
        "| Dataset | Goals | Compiled p50 | Compiled p95 | Interpreter p50 | Interpreter p95 | "
        f"Ratio of p50s (compiled / interpreter) | p50 <= {1e3 * TARGET_P50:g} ms | "
        f"p95 <= {1e3 * TARGET_P95:g} ms | OPT force-valid % (before) | kept | Same optimum | "
        "Compiled arm on the library |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: | --- | ---: | ---: |",
    ]
    for kind, rs in _by_dataset(rows).items():
        fast = np.array([r["opt"]["solve_time"] for r in rs])
        slow = np.array([r["opt_interpreter"]["solve_time"] for r in rs])
        p50, p95 = float(np.median(fast)), float(np.percentile(fast, 95))
        same = sum(r["opt_interpreter"]["same_optimum"] for r in rs)
        library = sum(r["opt_interpreter"]["compiled_library"] for r in rs)
        valid = 100.0 * sum(r["opt"]["force_valid"] for r in rs) / len(rs)
        before = TARGET_FORCE_VALID[kind]
        lines.append(
            f"| {kind.capitalize()} | {len(rs)} | {1e3 * p50:.1f} ms | {1e3 * p95:.1f} ms | "
            f"{1e3 * np.median(slow):.1f} ms | {1e3 * np.percentile(slow, 95):.1f} ms | "
            f"{p50 / np.median(slow):.2f} | {_target(p50, TARGET_P50)} | "
            f"{_target(p95, TARGET_P95)} | {valid:.1f} ({before:g}) | "
            f"{'yes' if valid >= before else 'NO'} | {same} of {len(rs)} | "
            f"{library} of {len(rs)} |"
        )
    return lines


def format_tables(meta: dict, rows: list[dict], literal: list[dict]) -> str:
    """The whole tables.md, from the run's facts and its raw rows alone."""
    data = _by_dataset(rows)
    n = meta["n"]
    lines = [
        "# assembler bench poses",
        "",
        f"Command: `{meta['command']}`",
        "",
        f"{meta['machine']} OPT on {meta['where']}; wall time "
        f"{meta['wall_time_s']:.0f} s; datasets seed {meta['seed']}, payload "
        f"{meta['payload_kg']:g} kg, f_max {meta['force_max_n']:g} N. Raw rows: goals.jsonl.gz "
        f"(one per dataset and goal: GEN, SIK, OPT, multi-start), literal.jsonl.gz (reduced vs "
        f"literal); run.json (this header). Rebuild: `assembler bench report <this folder>`.",
        "",
        f"Table 1: valid and force-valid poses, out of {n} goals per dataset (paper: out of "
        f"10,000; % beside both). 'Matches': the difference from the paper is within the 95 % "
        f"two-sample binomial interval (n = {n} here, {PAPER_N} there), else the difference "
        f"in points +- that half-width.",
        "",
        "| Dataset | Solver | Valid | Force-valid | Valid % (paper) | matches | "
        "Force-valid % (paper) | matches |",
        "| --- | --- | ---: | ---: | ---: | --- | ---: | --- |",
    ]
    for kind, rs in data.items():
        for key, solver in (
            ("gen", "GEN"),
            ("sik", "SIK"),
            ("opt", "OPT"),
            ("multi", f"OPT x{meta['starts']} starts"),
        ):
            valid = sum(r[key]["valid"] for r in rs)
            fvalid = sum(r[key]["force_valid"] for r in rs)
            paper = PAPER_TABLE1[kind].get(solver)
            if paper:
                pv, pf = paper[0] / 100, paper[1] / 100
                matches = (
                    raw.share_verdict(valid, n, pv, PAPER_N),
                    raw.share_verdict(fvalid, n, pf, PAPER_N),
                )
                cells = (
                    f"{100 * valid / n:.2f} ({pv:.2f}) | {matches[0]} | "
                    f"{100 * fvalid / n:.2f} ({pf:.2f}) | {matches[1]}"
                )
            else:
                cells = f"{100 * valid / n:.2f} |  | {100 * fvalid / n:.2f} | "
            lines.append(
                f"| {kind.capitalize() if key == 'gen' else ''} | {solver} | {valid} | "
                f"{fvalid} | {cells} |"
            )
    if all("violations" in r["sik"] for r in rows):
        lines += [
            "",
            "SIK's invalid poses by violated constraint (a pose can break several), and SIK "
            "valid if a missed end-effector goal alone were forgiven (the recourse rescales "
            "legs and 'the end effector position is recalculated accordingly', 3.3.1):",
            "",
            "| Dataset | Invalid | by constraint | only the end effector missed | valid if "
            "forgiven (paper's valid) | matches | Avg % reduced, mean abs, forgiven included "
            "(paper) | Avg max % reduced, forgiven included (paper) |",
            "| --- | ---: | --- | ---: | ---: | --- | ---: | ---: |",
        ]
        for kind, rs in data.items():
            invalid = [r["sik"]["violations"] for r in rs if not r["sik"]["valid"]]
            counts: dict[str, int] = {}
            for names in invalid:
                for name in names:
                    if name != "leg_force":
                        counts[name] = counts.get(name, 0) + 1
            forgiven_rows = [{**r, "sik": {**r["sik"], "valid": _forgiven(r["sik"])}} for r in rs]
            ee_only = sum(r["sik"]["valid"] for r in forgiven_rows) - sum(
                r["sik"]["valid"] for r in rs
            )
            forgiven = sum(r["sik"]["valid"] for r in forgiven_rows)
            paper_valid = PAPER_TABLE1[kind]["SIK"][0] / 100
            by = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
            row = table2_row(forgiven_rows)
            p2 = PAPER_TABLE2[kind]
            lines.append(
                f"| {kind.capitalize()} | {len(invalid)} | {by} | {ee_only} | "
                f"{100 * forgiven / n:.2f} ({paper_valid:.2f}) | "
                f"{raw.share_verdict(forgiven, n, paper_valid, PAPER_N)} | "
                f"{_beside(_reduced(row.mean_abs, p2[0])[0], p2[0])} | "
                f"{_beside(_reduced(row.max, p2[1])[0], p2[1])} |"
            )
    lines += [
        "",
        "Table 2: OPT against SIK (paper's figures in brackets; 'matches' as above, for a mean "
        "of per-goal values, the paper's sd taken as ours); OPT time per pose, one start. "
        "'Avg % reduced' read two ways: of the mean |leg force| over the 24 legs (ours), and of "
        "the mean over the 4 SPs of each SP's max |leg force|.",
        "",
        "| Dataset | Avg % reduced, mean abs (paper) | matches | Avg % reduced, per-SP max | "
        "matches | Avg max % reduced (paper) | matches | % improved (paper) | "
        "OPT time mean (paper) | median | p95 | max |",
        "| --- | ---: | --- | ---: | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for kind, rs in data.items():
        row = table2_row(rs)
        p = PAPER_TABLE2[kind]
        t = row.opt_time
        mean_abs, mean_abs_ok = _reduced(row.mean_abs, p[0])
        sp_max, sp_max_ok = _reduced(row.sp_max, p[0])
        mx, mx_ok = _reduced(row.max, p[1])
        lines.append(
            f"| {kind.capitalize()} | {_beside(mean_abs, p[0])} | {mean_abs_ok} | {sp_max} | "
            f"{sp_max_ok} | {_beside(mx, p[1])} | {mx_ok} | {row.improved:.1f} ({p[2]}) | "
            f"{1e3 * t.mean():.1f} ms ({p[3]} s) | {1e3 * np.median(t):.1f} ms | "
            f"{1e3 * np.percentile(t, 95):.1f} ms | {1e3 * t.max():.1f} ms |"
        )
    lines += interpreter_lines(rows)
    lines += [
        "",
        "Figure 7 panel B: max-force improvement factor of OPT over GEN and SIK (base max "
        "|leg force| / OPT's), over goals where both are valid. Paper (Section 5.2, of SIK): "
        '"the forces are at least halved between 70 % and 80 % of the time, with improvement '
        'factors over 8 in some cases".',
        "",
        "| Dataset | Base | Goals | factor >= 2 | median factor | largest factor |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for kind, rs in data.items():
        for base in ("gen", "sik"):
            count, halved, median, largest = factor_stats(rs, base)
            lines.append(
                f"| {kind.capitalize() if base == 'gen' else ''} | {base.upper()} | {count} | "
                f"{halved:.1f} % | {median:.2f} | {largest:.2f} |"
            )
    lit = _by_dataset(literal)
    if lit:
        lines += [
            "",
            "Formulations side by side: same goals, same same-SP start, same process, "
            "one after the other",
            "",
            "| Dataset | Goals | Reduced median | Literal median | Ratio of medians | "
            "Ratio of means | Both optimal, same max force (1e-3 N) |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
    for kind, pairs in lit.items():
        ours = np.array([p["reduced"]["solve_time"] for p in pairs])
        lits = np.array([p["literal"]["solve_time"] for p in pairs])
        optimal = [
            p for p in pairs if p["reduced"]["status"] == p["literal"]["status"] == "optimal"
        ]
        agree = sum(
            abs(p["reduced"]["max_force"] - p["literal"]["max_force"]) < 1e-3 for p in optimal
        )
        lines.append(
            f"| {kind.capitalize()} | {len(ours)} | {1e3 * np.median(ours):.1f} ms | "
            f"{1e3 * np.median(lits):.1f} ms | {np.median(lits) / np.median(ours):.2f} | "
            f"{lits.mean() / ours.mean():.2f} | {agree} of {len(optimal)} |"
        )
    gaps = [r["opt"]["force_gap"] for r in rows if r["opt"]["valid"] and "force_gap" in r["opt"]]
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["opt"]["status"]] = statuses.get(r["opt"]["status"], 0) + 1
    lines.append("")
    if gaps:
        lines.append(
            "Numpy re-check: every OPT answer is the numpy core's evaluation of its plates; "
            f"max |IPOPT leg force - numpy statics| over valid answers = "
            f"{max(g for g in gaps if g is not None):.2e} N."
        )
    lines.append(f"OPT statuses (one start, all datasets): {statuses}.")
    return "\n".join(lines) + "\n"


# --- plots ---------------------------------------------------------------------


def plot(rows: list[dict], force_max: float, out_dir: Path) -> list[Path]:
    """Figure 7 (A: OPT max force against GEN and SIK; B: the improvement factor) and
    Figure 8 (OPT time per pose), from the goal rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = _by_dataset(rows)
    fig, axes = plt.subplots(2, len(data), figsize=(5 * len(data), 9), squeeze=False)
    for col, (kind, rs) in enumerate(data.items()):
        ax, bx = axes[0, col], axes[1, col]
        for base, colour in (("gen", "tab:grey"), ("sik", "tab:orange")):
            pts = np.array(
                [
                    (r[base]["max_force"], r["opt"]["max_force"])
                    for r in rs
                    if r[base]["valid"] and r["opt"]["valid"]
                ]
            )
            if not len(pts):
                continue
            ax.scatter(
                pts[:, 0],
                pts[:, 1],
                s=4,
                alpha=0.5,
                label=f"{base.upper()} ({len(pts)})",
                color=colour,
            )
            draw_factor_share(bx, pts[:, 0] / pts[:, 1], f"OPT over {base.upper()}", colour)
        top = max(ax.get_xlim()[1], ax.get_ylim()[1])
        ax.plot([0, top], [0, top], "k:", lw=0.8, label="equal")
        ax.axhline(force_max, color="tab:green", lw=0.8, label="f_max")
        ax.axvline(force_max, color="tab:green", lw=0.8)
        ax.set(
            xscale="log",
            yscale="log",
            title=f"(A) {kind}: max |leg force|",
            xlabel="GEN / SIK max force (N)",
            ylabel="OPT max force (N)",
        )
        log_ticks(ax.xaxis)
        log_ticks(ax.yaxis)
        ax.legend(fontsize=7, markerscale=3)
        factor_axes(
            bx,
            f"(B) {kind}: improvement factor of OPT",
            "base max force / OPT max force",
            "goals",
            2.0,
            "factor 2 (forces halved)",
        )
    fig.tight_layout()
    fig7 = out_dir / "fig7_max_force.png"
    fig.savefig(fig7, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(data), figsize=(5 * len(data), 3.8), squeeze=False)
    for ax, (kind, rs) in zip(axes[0], data.items()):
        t = np.array([r["opt"]["solve_time"] for r in rs]) * 1e3
        ax.hist(t, bins=np.geomspace(max(t.min(), 1.0), t.max() * 1.01, 40), color="tab:blue")
        ax.axvline(np.median(t), color="k", ls="--", lw=0.8, label=f"median {np.median(t):.1f} ms")
        ax.axvline(
            np.percentile(t, 95),
            color="tab:red",
            ls=":",
            lw=0.8,
            label=f"p95 {np.percentile(t, 95):.1f} ms",
        )
        ax.set(xscale="log", title=f"{kind}: OPT time per pose", xlabel="ms", ylabel="poses")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig8 = out_dir / "fig8_opt_time.png"
    fig.savefig(fig8, dpi=110)
    plt.close(fig)
    return [fig7, fig8]


GOALS_FILE = "goals.jsonl.gz"
TABLES_FILE = "tables.md"
LITERAL_FILE = "literal.jsonl.gz"


def report(out_dir: Path, figures_dir: Path) -> tuple[str, list[Path]]:
    """Rebuild: tables.md's text from run.json, goals.jsonl.gz and literal.jsonl.gz alone;
    Figures 7 and 8 drawn into ``figures_dir``."""
    meta = raw.open_results(out_dir, figures_dir)
    rows = raw.read_rows(out_dir / GOALS_FILE)
    literal = raw.read_rows(out_dir / LITERAL_FILE) if (out_dir / LITERAL_FILE).is_file() else []
    return format_tables(meta, rows, literal), plot(rows, meta["force_max_n"], figures_dir)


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
    interpreter: bool = True,
) -> int:
    where = batch.parse_scheduler(scheduler, workers)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = raw.started()
    runs = []
    # one pool for every dataset: models built once per process
    with batch.connect(where) as cluster:
        for kind in KINDS:
            print(f"[bench] {kind}: {n} goals", file=sys.stderr)
            runs.append(
                run_dataset(
                    config, kind, n, seed, starts, cluster, literal_n, data_dir, interpreter
                )
            )
    meta = raw.run_meta(
        "poses", command, where.describe(), start, config, n=n, seed=seed, starts=starts
    )
    rows = [row for run in runs for row in goal_rows(run)]
    literal = [row for run in runs for row in literal_rows(run)]
    raw.write_meta(out_dir, meta)
    raw.write_rows(out_dir / GOALS_FILE, rows)
    raw.write_rows(out_dir / LITERAL_FILE, literal)
    raw.write_table(
        out_dir / TABLES_FILE,
        format_tables(meta, rows, literal),
        plot(rows, config.force_max, out_dir),
    )
    return 0
