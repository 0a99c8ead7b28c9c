"""``assembler bench locked-legs``: how much of the workspace survives failed actuators.

Goals: the first n of the Uniform and Extreme datasets (seed as given). Locks, each solved
by OPT (one same-SP start) on every goal, beside the unlocked baseline on the same goals:

- ``rest``: each of the 24 legs alone, at its rest length;
- ``quarter``: each leg alone at L_min + 25 % of its stroke;
- ``pair``: two legs in adjacent SPs: leg j of SP i with leg (j + 3) mod 6 of SP i + 1
  (i = 0..N-2, j = 0 and 1), both at their rest lengths;
- ``sp``: all six legs of one SP at their rest lengths, each SP in turn.

Valid: the numpy core's validity and every locked leg at its length (to ``LOCK_TOL``);
force-valid: valid with every |leg force| <= f_max. Raw rows: one per goal and case
(``goals.jsonl.gz``); ``results.md`` and ``locked_legs.png`` follow from them alone.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.bench import raw
from assembler_ros.bench.poses import load_or_generate
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.joints import LEGS_PER_SP, joint_name
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.plotting import save_figure

KINDS = ("uniform", "extreme")
BASELINE = "baseline"
GROUPS = ("rest", "quarter", "pair", "sp")
GROUP_TITLES = {
    "rest": "one leg locked at its rest length",
    "quarter": "one leg locked at L_min + 25 % of its stroke",
    "pair": "two legs in adjacent SPs locked at their rest lengths",
    "sp": "a whole SP locked at its rest lengths",
}
ROWS, TABLE, FIGURE = "goals.jsonl.gz", "results.md", "locked_legs.png"
PAIR_LEGS = (0, 1)  # legs of the lower SP paired with the opposite leg of the SP above


def lock_cases(config: AssemblerConfig) -> dict[str, LegLocks]:
    """case name -> locks; the baseline (nothing locked) first, then the groups in order."""
    n = config.num_sps
    rest = chain_leg_lengths(config, config.rest_plates())
    name = joint_name
    cases = {BASELINE: LegLocks()}
    for k in range(LEGS_PER_SP * n):
        cases[f"rest:{name(k, n)}"] = LegLocks.of(config, {name(k, n): float(rest.flat[k])})
    for k in range(LEGS_PER_SP * n):
        sp = config.sp(k // LEGS_PER_SP)
        quarter = sp.length_min + 0.25 * (sp.length_max - sp.length_min)
        cases[f"quarter:{name(k, n)}"] = LegLocks.of(config, {name(k, n): quarter})
    for i in range(n - 1):
        for j in PAIR_LEGS:
            a, b = f"sp{i}_leg{j}", f"sp{i + 1}_leg{(j + 3) % LEGS_PER_SP}"
            cases[f"pair:{a}+{b}"] = LegLocks.of(
                config, {a: float(rest[i, j]), b: float(rest[i + 1, (j + 3) % LEGS_PER_SP])}
            )
    for i in range(n):
        cases[f"sp:sp{i}"] = LegLocks.of(
            config, {f"sp{i}_leg{j}": float(rest[i, j]) for j in range(LEGS_PER_SP)}
        )
    return cases


def solve_locked(config: AssemblerConfig, item: tuple[np.ndarray, LegLocks]) -> dict:
    """A batch task: OPT (one same-SP start) at a goal with the locks; the row's results."""
    goal, locks = item
    r = solve(config, PoseRequest(goal, options=OptOptions(locks=locks)))
    valid = r.report.valid and not locks.broken(config.num_sps, r.report.leg_lengths)
    return {
        "status": r.status.value,
        "valid": bool(valid),
        "force_valid": bool(valid and r.report.max_force <= config.force_max),
        "max_force": r.report.max_force,
        "solve_time": r.solve_time,
    }


def run(
    config: AssemblerConfig, n: int, seed: int, cluster: batch.Cluster, data_dir: Path | None
) -> list[dict]:
    cases = lock_cases(config)
    rows = []
    for kind in KINDS:
        goals, _ = load_or_generate(config, kind, n, seed, data_dir)
        items = [(name, k) for name in cases for k in range(n)]
        with tqdm(total=len(items), desc=f"{kind} locks", file=sys.stderr, leave=False) as bar:
            results = batch.run_ordered(
                cluster, solve_locked, config, [(goals[k], cases[c]) for c, k in items], bar
            )
        rows += [
            {"dataset": kind, "index": k, "case": c, **res} for (c, k), res in zip(items, results)
        ]
    return rows


def _shares(rows: list[dict]) -> dict[tuple[str, str], tuple[float, float, int]]:
    """(dataset, case) -> (% valid, % force-valid, goals)."""
    out: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        out.setdefault((r["dataset"], r["case"]), []).append(r)
    return {
        key: (
            100.0 * sum(r["valid"] for r in rs) / len(rs),
            100.0 * sum(r["force_valid"] for r in rs) / len(rs),
            len(rs),
        )
        for key, rs in out.items()
    }


def _cases(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(r["case"] for r in rows))


def format_table(meta: dict, rows: list[dict]) -> str:
    shares = _shares(rows)
    kinds = [k for k in KINDS if (k, BASELINE) in shares]
    head = " | ".join(f"{k.capitalize()} % valid | {k.capitalize()} % force-valid" for k in kinds)
    lines = [
        "# assembler bench locked-legs",
        "",
        f"Command: `{meta['command']}`",
        "",
        f"{meta['machine']} {meta['where']}; wall time {meta['wall_time_s']:.0f} s; goals: "
        f"the first {meta['n']} of each dataset (seed {meta['seed']}); payload "
        f"{meta['payload_kg']:g} kg, f_max {meta['force_max_n']:g} N. OPT from one same-SP "
        "start per goal and lock; valid: the numpy core's validity with every locked leg at "
        "its length (1 um); force-valid: valid and every |leg force| <= f_max. Raw rows: "
        f"{ROWS} (one per dataset, goal and case). Rebuild: `assembler bench report "
        "<this folder>`.",
        "",
        "Summary per kind of lock: the mean, worst and best case over its cases "
        "(valid / force-valid %), the unlocked baseline beside it.",
        "",
        "| Locks | Cases | "
        + " | ".join(f"{k.capitalize()} mean | worst | best" for k in kinds)
        + " |",
        "| --- | ---: | " + " | ".join("---: | ---: | ---:" for _ in kinds) + " |",
    ]

    def pair(v: tuple[float, float, int]) -> str:
        return f"{v[0]:.1f} / {v[1]:.1f}"

    lines.append(
        "| unlocked baseline | 1 | "
        + " | ".join(f"{pair(shares[(k, BASELINE)])} | - | -" for k in kinds)
        + " |"
    )
    cases = _cases(rows)
    for group in GROUPS:
        members = [c for c in cases if c.startswith(f"{group}:")]
        if not members:
            continue
        cells = []
        for k in kinds:
            vals = np.array([shares[(k, c)][:2] for c in members])
            ranked = sorted(members, key=lambda c: (shares[(k, c)][1], shares[(k, c)][0]))
            worst, best = ranked[0], ranked[-1]  # by force-valid, then valid
            cells.append(
                f"{vals[:, 0].mean():.1f} / {vals[:, 1].mean():.1f} | "
                f"{pair(shares[(k, worst)])} ({worst.split(':', 1)[1]}) | "
                f"{pair(shares[(k, best)])} ({best.split(':', 1)[1]})"
            )
        lines.append(f"| {GROUP_TITLES[group]} | {len(members)} | {' | '.join(cells)} |")
    lines += ["", "Every case:", "", f"| Case | Locked legs | {head} |"]
    lines.append("| --- | --- | " + " | ".join("---: | ---:" for _ in kinds) + " |")
    for c in cases:
        legs = c.split(":", 1)[1] if ":" in c else "none"
        row = " | ".join(f"{shares[(k, c)][0]:.1f} | {shares[(k, c)][1]:.1f}" for k in kinds)
        lines.append(f"| {c.split(':')[0]} | {legs} | {row} |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], out_dir: Path) -> list[Path]:
    """Force-valid share per case, one panel per dataset, the baseline as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shares = _shares(rows)
    kinds = [k for k in KINDS if (k, BASELINE) in shares]
    cases = [c for c in _cases(rows) if c != BASELINE]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(14, 4.2 * len(kinds)), squeeze=False)
    colours = {"rest": "tab:blue", "quarter": "tab:orange", "pair": "tab:purple", "sp": "tab:red"}
    for ax, kind in zip(axes[:, 0], kinds):
        x = np.arange(len(cases))
        for group in GROUPS:
            idx = [i for i, c in enumerate(cases) if c.startswith(f"{group}:")]
            if idx:
                ax.bar(
                    x[idx],
                    [shares[(kind, cases[i])][1] for i in idx],
                    color=colours[group],
                    label=GROUP_TITLES[group],
                )
                ax.plot(
                    x[idx],
                    [shares[(kind, cases[i])][0] for i in idx],
                    "k.",
                    ms=4,
                    label="valid" if group == GROUPS[0] else None,
                )
        base_valid, base_fv, _ = shares[(kind, BASELINE)]
        ax.axhline(
            base_fv, color="tab:green", lw=1.2, label=f"unlocked force-valid {base_fv:.1f} %"
        )
        ax.axhline(
            base_valid,
            color="tab:green",
            lw=1.0,
            ls=":",
            label=f"unlocked valid {base_valid:.1f} %",
        )
        ax.set_xticks(x, [c.split(":", 1)[1] for c in cases], rotation=90, fontsize=6)
        lowest = min(min(shares[(kind, c)][:2]) for c in cases + [BASELINE])
        ax.set(
            ylim=(max(0.0, 5 * math.floor(lowest / 5) - 5), 101),  # the differences, not 0-100
            ylabel="% of goals (bars: force-valid)",
            title=f"{kind.capitalize()}: OPT with locked legs, "
            f"{shares[(kind, BASELINE)][2]} goals",
        )
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    return [save_figure(fig, out_dir / FIGURE)]


def main(
    config: AssemblerConfig,
    out_dir: Path,
    command: str,
    n: int,
    seed: int,
    where: batch.Scheduler,
    data_dir: Path | None = None,
) -> int:
    """The study on the first n goals of each dataset, run where ``where`` says."""
    out_dir.mkdir(parents=True, exist_ok=True)
    start = raw.started()
    with batch.connect(where) as cluster:
        rows = run(config, n, seed, cluster, data_dir)
    meta = raw.run_meta("locked_legs", command, where.describe(), start, config, n=n, seed=seed)
    raw.save_run(out_dir, meta, ROWS, rows, TABLE, format_table, plot)
    return 0
