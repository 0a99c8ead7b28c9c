"""``assembler bench identification``: payload identification end to end on the simulated
robot, payloads 0 / 2 / 5 / 10 / 20 kg with 3 centres of mass each.

Each case starts the simulated stack (``bench.soak.sim_stack``) with the simulator carrying
that payload (the leg driver's ``simulate_payload_mass`` / ``simulate_payload_point``; the
load cells' default 0.2 N noise, 1 um and 1 mN wire rounding) while the planner and the
state node are configured with the description's 5 kg at the end-effector origin; enables,
and runs the identification motion through the state node's session
(``StackClient.identify_payload``: hold where it stands, then at the two tilts of
``core.payload_id.identification_goals``). The estimate is the latched
``/state/payload_estimate`` (mass, com) and the ``state: payload`` report (sigmas, which com
components are identified). Targets: |mass error| <= MASS_TARGET and, for every identified
com component, |error| <= COM_TARGET.

Raw rows: ``cases.jsonl.gz`` (one per case); ``results.md`` is rebuilt from them and
``run.json`` alone (``assembler bench report``).
"""

from __future__ import annotations

import argparse
import ast
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from assembler_ros.bench import raw
from assembler_ros.bench.soak import sim_stack
from assembler_ros.client import StackError
from assembler_ros.core.config import load_config
from assembler_ros.core.methods import Method, values
from assembler_ros.plotting import save_figure

ROWS, TABLE, FIGURE = "cases.jsonl.gz", "results.md", "identification.png"
DEFAULT_OUT = "bench/results/identification"
MASSES = (0.0, 2.0, 5.0, 10.0, 20.0)  # kg
COMS = ((0.0, 0.0, 0.05), (0.05, -0.03, 0.10), (-0.04, 0.06, 0.02))  # m, end-effector frame
MASS_TARGET = 0.05  # kg
COM_TARGET = 0.005  # m, each identified component
ENABLE_TRIES = 3  # a first enable may see a stale sample (refused, as it must be)
REPORT_WAIT = 2.0  # s for the state node's payload report after the estimate


def _listed(text: str) -> list[Any]:
    """A diagnostic value written from a Python list ('[0.1, nan]', '[True, False]')."""
    return ast.literal_eval(text.replace("nan", "None"))


def case(method: str, log: Path, mass: float, com: tuple[float, float, float]) -> dict:
    """One stack run; its row."""
    driver = (
        ("simulate_payload_mass", repr(float(mass))),
        ("simulate_payload_point", "[" + ", ".join(repr(float(c)) for c in com) + "]"),
    )
    row: dict[str, Any] = {"mass_kg": mass, "com_m": list(com)}
    t0 = time.monotonic()
    with sim_stack(method, log, "bench_identification", driver) as (_, client):
        for attempt in range(ENABLE_TRIES):
            try:
                client.enable(True)
                break
            except StackError:
                if attempt == ENABLE_TRIES - 1:
                    raise
                time.sleep(0.2)
        sent = time.monotonic()
        try:
            message, estimate = client.identify_payload()
        except StackError as e:
            return {**row, "status": "failed", "message": str(e)}
        report = client.diagnostic("state: payload").wait(
            sent, REPORT_WAIT, "state: payload report", lambda s: "mass_std_kg" in str(s.values)
        )
    kv = {v.key: v.value for v in report.values}
    c = estimate.inertia.com
    return {
        **row,
        "status": kv["status"],
        "message": message,
        "est_mass_kg": estimate.inertia.m,
        "est_com_m": [c.x, c.y, c.z],
        "mass_std_kg": float(kv["mass_std_kg"]),
        "com_std_m": _listed(kv["com_std_m"]),
        "identified": _listed(kv["identified"]),
        "poses": int(kv["poses"]),
        "samples": int(kv["samples"]),
        "seconds": time.monotonic() - t0,
    }


def errors(row: dict) -> tuple[float, float | None]:
    """(|mass error| kg, max |com error| over identified components m, None if none)."""
    mass = abs(row["est_mass_kg"] - row["mass_kg"])
    com = [abs(e - t) for e, t, ok in zip(row["est_com_m"], row["com_m"], row["identified"]) if ok]
    return mass, max(com) if com else None


def format_table(meta: dict[str, Any], rows: list[dict]) -> str:
    """results.md from run.json's facts and the raw rows."""
    ran = [r for r in rows if r["status"] == "ok"]
    worst_mass = max((errors(r)[0] for r in ran), default=float("nan"))
    com_errs = [e for r in ran if (e := errors(r)[1]) is not None]
    worst_com = max(com_errs, default=float("nan"))
    all_ran = len(ran) == len(rows)
    lines = [
        "# Payload identification on the simulated robot",
        "",
        f"Command: `{meta['command'].strip()}`",
        "",
        f"{meta['machine']} {meta['wall_time_s']:.0f} s wall; planner method {meta['method']}.",
        "",
        "Each case: the simulator carries the payload (default load-cell noise 0.2 N, 1 um / "
        "1 mN wire), every node is configured with 5 kg at the end-effector origin; the state "
        "node's identification session over three held poses (where the robot stands, then "
        "two tilts of `identification_goals`, planned and executed), 2.5 s each.",
        "",
        "| target | worst | verdict |",
        "| --- | --- | --- |",
        f"| mass error <= {1e3 * MASS_TARGET:g} g, every case | {1e3 * worst_mass:.2f} g | "
        f"{'met' if all_ran and worst_mass <= MASS_TARGET else 'MISSED'} |",
        f"| identified com component error <= {1e3 * COM_TARGET:g} mm | "
        f"{1e3 * worst_com:.3f} mm | "
        f"{'met' if all_ran and com_errs and worst_com <= COM_TARGET else 'MISSED'} |",
        "",
        "| true mass kg | true com mm | status | mass kg (+- 1 sigma) | mass error g | "
        "com mm (identified) | com error mm (identified) | poses | readings |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        truth = np.round(1e3 * np.array(r["com_m"]), 1).tolist()
        if r["status"] != "ok":
            lines.append(
                f"| {r['mass_kg']:g} | {truth} | {r['status']}: {r['message']} | - | - | - | - | "
                "- | - |"
            )
            continue
        mass_err, com_err = errors(r)
        com = ", ".join(
            f"{1e3 * c:.2f}" if ok else "-" for c, ok in zip(r["est_com_m"], r["identified"])
        )
        lines.append(
            f"| {r['mass_kg']:g} | {truth} | ok | {r['est_mass_kg']:.4f} +- "
            f"{r['mass_std_kg']:.4f} | {1e3 * mass_err:.2f} | [{com}] | "
            + ("-" if com_err is None else f"{1e3 * com_err:.3f}")
            + f" | {r['poses']} | {r['samples']} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], out_dir: Path) -> list[Path]:
    """Mass and com errors per case against the targets."""
    import matplotlib.pyplot as plt

    ran = [r for r in rows if r["status"] == "ok"]
    labels = [f"{r['mass_kg']:g} kg\ncom {k % len(COMS) + 1}" for k, r in enumerate(ran)]
    x = np.arange(len(ran))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    top.bar(x, [1e3 * errors(r)[0] for r in ran], color="tab:blue", label="|mass error|")
    top.plot(x, [1e3 * r["mass_std_kg"] for r in ran], "k_", ms=14, label="stated 1 sigma")
    top.axhline(
        1e3 * MASS_TARGET, color="tab:red", ls="--", label=f"target {1e3 * MASS_TARGET:g} g"
    )
    top.set(ylabel="mass error, g (log)", yscale="log", ylim=(0.01, 200))
    top.set_title(f"Payload identification on the simulated robot ({len(ran)} cases)")
    top.legend(fontsize=8, loc="upper right")
    com = {k: c for k, r in enumerate(ran) if (c := errors(r)[1]) is not None}
    bottom.bar(
        x[list(com)],
        [1e3 * c for c in com.values()],
        color="tab:green",
        label="max |com error| over identified components (0 kg: none identified)",
    )
    bottom.axhline(
        1e3 * COM_TARGET, color="tab:red", ls="--", label=f"target {1e3 * COM_TARGET:g} mm"
    )
    bottom.set(ylabel="com error, mm (log)", yscale="log", ylim=(0.005, 20))
    bottom.set_xticks(x, labels, fontsize=7)
    bottom.legend(fontsize=8, loc="upper right")
    return [save_figure(fig, out_dir / FIGURE)]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="assembler bench identification", description=__doc__.splitlines()[0]
    )
    p.add_argument("--masses", type=float, nargs="+", default=list(MASSES), metavar="KG")
    p.add_argument("--method", choices=values(Method), default=Method.AUTO.value)
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT))
    return p


def main(argv: list[str]) -> int:
    p = parser()
    args = p.parse_args(argv)
    if not all(np.isfinite(m) and m >= 0 for m in args.masses):
        p.error(f"--masses: finite masses >= 0 kg, got {args.masses}")
    args.out.mkdir(parents=True, exist_ok=True)
    start = raw.started()
    rows = []
    for mass in args.masses:
        for com in COMS:
            rows.append(case(args.method, args.out / "nodes.log", mass, com))
            print(f"bench identification: {rows[-1]}", file=sys.stderr, flush=True)
    meta = raw.run_meta(
        "identification",
        " ".join(["assembler bench identification", *argv]),
        "the simulated stack, one per case",
        start,
        load_config(),
        method=args.method,
    )
    raw.save_run(args.out, meta, ROWS, rows, TABLE, format_table, plot)
    return 0
