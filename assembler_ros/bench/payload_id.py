"""``assembler bench payload-id``: how well the load cells identify the payload.

Poses: for each of the first n Uniform goals (seed as given), the robot's end effector there
and at :func:`core.payload_id.identification_goals`' two tilts about horizontal axes, each
solved by OPT (one same-SP start, the configured payload); a goal counts where every pose
its scenario holds is valid. Per scenario and goal, a payload is drawn (mass uniform in
MASS_RANGE, centre of mass uniform in COM_BOX, end-effector frame; seeded per scenario and
goal) and a /joint_states recording is simulated (:func:`simulate_recording`): each pose
held ``hold`` s at RATE, readings the statics of the true robot plus Gaussian noise (and a
constant per-leg offset error in one scenario), on the CAN wire's resolution (lengths 1 um,
forces 1 mN), with linear leg moves at velocity_max between the holds. The recording goes
through ``held_poses`` and ``identify_payload`` against the configured description, as
``assembler identify`` would take it.

Scenarios (SCENARIOS): the baseline (3 poses at 0.35 rad, 2 s holds, 0.2 N noise: the
simulator's), and one change each: longer holds, smaller tilts, one pose only, more noise,
load-cell offsets left after calibration, the description's masses off, no payload at all.

Raw rows: one per scenario and goal (``trials.jsonl.gz``: truth, estimate, sigmas, what was
identified, holds found, the time of held_poses + identify_payload); ``results.md`` and
``payload_id.png`` follow from them alone.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.bench import raw
from assembler_ros.bench.poses import load_or_generate
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.payload_id import (
    MASS_SIGMAS,
    held_poses,
    identification_goals,
    identify_payload,
)
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.plotting import save_figure

RATE = 50.0  # Hz: /joint_states (the leg driver's publish_rate_hz)
LENGTH_WIRE = 1e-6  # m: a length on the CAN wire
FORCE_WIRE = 1e-3  # N: a load-cell reading on the CAN wire
MASS_RANGE = (0.5, 10.0)  # kg, the drawn payloads
COM_BOX = ((-0.1, 0.1), (-0.1, 0.1), (0.0, 0.2))  # m per end-effector axis, the drawn com
RAW_OFFSET = 5.0  # N, sigma of an uncalibrated load cell's zero (the calibrated scenarios)
COVERAGE_SIGMAS = 2.0  # an error within this many stated sigma is covered (95 % if honest)
ROWS, TABLE, FIGURE = "trials.jsonl.gz", "results.md", "payload_id.png"


@dataclasses.dataclass(frozen=True)
class Scenario:
    """poses: 1 (the goal) or 3 (and its two tilts); tilt: rad; hold: s per pose; noise: N
    per reading; offset_error: N, sigma of a constant per-leg offset left in the readings;
    mass_error: relative sigma of each body's mass in the true robot against the
    description; payload: False for none at all; calibrated: the load cells read with raw
    offsets (RAW_OFFSET sigma per leg), estimated by a calibration hold of ``hold`` s at the
    first pose without the payload (reading - the description's statics) and subtracted."""

    title: str
    poses: int = 3
    tilt: float = 0.35
    hold: float = 2.0
    noise: float = 0.2
    offset_error: float = 0.0
    mass_error: float = 0.0
    payload: bool = True
    calibrated: bool = False


SCENARIOS = {
    "baseline": Scenario("3 poses (tilt 0.35 rad), 2 s holds, noise 0.2 N"),
    "hold_10s": Scenario("baseline with 10 s holds", hold=10.0),
    "tilt_0.2": Scenario("baseline, tilt 0.2 rad", tilt=0.2),
    "tilt_0.1": Scenario("baseline, tilt 0.1 rad", tilt=0.1),
    "one_pose": Scenario("one pose only (com along gravity unseen)", poses=1),
    "noise_1N": Scenario("baseline, noise 1 N", noise=1.0),
    "offsets_0.5N": Scenario("baseline + offsets left by calibration, 0.5 N", offset_error=0.5),
    "masses_1pct": Scenario("baseline, description's masses 1 % off", mass_error=0.01),
    "no_payload": Scenario("baseline without a payload", payload=False),
    "calibrated": Scenario(
        "baseline, raw offsets 5 N calibrated at the first pose without payload",
        calibrated=True,
    ),
    "masses_1pct_cal": Scenario(
        "masses 1 % off, offsets calibrated so", mass_error=0.01, calibrated=True
    ),
}
TILTS = sorted({s.tilt for s in SCENARIOS.values()})


def simulate_recording(
    truth: AssemblerConfig,
    stacks: list[np.ndarray],
    hold: float,
    noise: float,
    offsets: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps (K,) s, lengths (K, 6N) m, forces (K, 6N) N) of the robot ``truth`` holding
    each stack ``hold`` s, read at RATE on the wire's resolution, with a linear leg move at
    velocity_max between holds. A hold's readings: the statics + ``offsets`` (6N,) +
    Gaussian noise; a move's forces are interpolated between its ends (no hold uses them)."""
    L, F = [], []
    per_hold = int(round(hold * RATE))
    prev = None
    for plates in stacks:
        lengths = chain_leg_lengths(truth, plates).ravel()
        forces = leg_forces(truth, plates).ravel() + offsets
        if prev is not None:
            steps = max(2, math.ceil(np.abs(lengths - prev[0]).max() / truth.velocity_max * RATE))
            s = np.linspace(0.0, 1.0, steps, endpoint=False)[1:, None]
            L.append((1 - s) * prev[0] + s * lengths)
            jitter = rng.normal(0.0, noise, (len(s), len(forces)))
            F.append((1 - s) * prev[1] + s * forces + jitter)
        L.append(np.tile(lengths, (per_hold, 1)))
        F.append(forces + rng.normal(0.0, noise, (per_hold, len(forces))))
        prev = lengths, forces
    lengths_all = np.round(np.concatenate(L) / LENGTH_WIRE) * LENGTH_WIRE
    forces_all = np.round(np.concatenate(F) / FORCE_WIRE) * FORCE_WIRE
    return np.arange(len(lengths_all)) / RATE, lengths_all, forces_all


def true_robot(
    config: AssemblerConfig, scenario: Scenario, rng: np.random.Generator
) -> tuple[AssemblerConfig, float, np.ndarray]:
    """(the true robot with its payload, the payload's mass kg, its com (3,) m)."""
    mass = float(rng.uniform(*MASS_RANGE)) if scenario.payload else 0.0
    com = np.array([rng.uniform(lo, hi) for lo, hi in COM_BOX])
    changes: dict = {"payload_mass": mass, "payload_point": com}
    if scenario.mass_error:
        e = scenario.mass_error
        changes.update(
            plate_masses=config.plate_masses * (1 + rng.normal(0.0, e, len(config.plate_masses))),
            motor_mass=config.motor_mass * (1 + rng.normal(0.0, e)),
            shaft_mass=config.shaft_mass * (1 + rng.normal(0.0, e)),
        )
    return config.replace(**changes), mass, com


def trial(
    config: AssemblerConfig, scenario: Scenario, stacks: list[np.ndarray], seed: tuple
) -> dict:
    """One identification: the row's truth, estimate and timing."""
    rng = np.random.default_rng(seed)
    truth, mass, com = true_robot(config, scenario, rng)
    sigma = RAW_OFFSET if scenario.calibrated else scenario.offset_error
    offsets = rng.normal(0.0, sigma, 6 * config.num_sps)
    t, L, F = simulate_recording(truth, stacks, scenario.hold, scenario.noise, offsets, rng)
    zero = calibration(config, truth, stacks[0], scenario, offsets, rng)
    started = time.perf_counter()
    held = held_poses(config, t, L, F, offsets=zero)
    e = identify_payload(config, held)
    elapsed = time.perf_counter() - started
    return {
        "mass": mass,
        "com": com.tolist(),
        "holds": len(held),
        "status": e.status,
        "est_mass": _num(e.mass),
        "mass_std": _num(e.mass_std),
        "est_com": [_num(x) for x in e.com],
        "com_std": [_num(x) for x in e.com_std],
        "identified": e.identified.tolist(),
        "unobservable": e.unobservable.tolist(),
        "residual_rms": _num(e.residual_rms),
        "time_ms": 1e3 * elapsed,
    }


def calibration(
    config: AssemblerConfig,
    truth: AssemblerConfig,
    plates: np.ndarray,
    scenario: Scenario,
    offsets: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray | None:
    """The offsets (6N,) N a calibration hold at ``plates`` without the payload estimates:
    mean reading - the description's statics there; None where the scenario has none."""
    if not scenario.calibrated:
        return None
    empty = truth.replace(payload_mass=0.0)
    _, _, F = simulate_recording(empty, [plates], scenario.hold, scenario.noise, offsets, rng)
    return F.mean(axis=0) - leg_forces(config.replace(payload_mass=0.0), plates).ravel()


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def solve_stack(config: AssemblerConfig, goal: np.ndarray) -> list | None:
    """A batch task: OPT (one same-SP start) at a goal; its plates as nested lists, or None
    where the answer is not valid."""
    r = solve(config, PoseRequest(goal))
    return r.report.T_base_plate.tolist() if r.report.valid else None


def run(
    config: AssemblerConfig, n: int, seed: int, cluster: batch.Cluster, data_dir: Path | None
) -> list[dict]:
    goals, _ = load_or_generate(config, "uniform", n, seed, data_dir)
    pose_goals = {
        (k, tilt): identification_goals(taa_to_transform(g), tilt, config.gravity)
        for k, g in enumerate(goals)
        for tilt in TILTS
    }
    # the untilted goal is the same for every tilt: solved once
    items = [(k, 0.0, 0) for k in range(n)]
    items += [(k, tilt, j) for k in range(n) for tilt in TILTS for j in (1, 2)]
    requests = [pose_goals[(k, tilt or TILTS[0])][j] for k, tilt, j in items]
    with tqdm(total=len(requests), desc="OPT poses", file=sys.stderr, leave=False) as bar:
        plates = batch.run_ordered(cluster, solve_stack, config, requests, bar)
    solved = {item: p for item, p in zip(items, plates)}
    rows = []
    for s_index, (name, scenario) in enumerate(SCENARIOS.items()):
        for k in tqdm(range(n), desc=name, file=sys.stderr, leave=False):
            keys = [(k, 0.0, 0), (k, scenario.tilt, 1), (k, scenario.tilt, 2)][: scenario.poses]
            row: dict = {"scenario": name, "index": k, "reachable": all(solved[x] for x in keys)}
            if row["reachable"]:
                stacks = [np.array(solved[x]) for x in keys]
                row.update(trial(config, scenario, stacks, (seed, s_index, k)))
            rows.append(row)
    return rows


# --- the table and the figure -------------------------------------------------------


def errors(r: dict) -> dict[str, float]:
    """A row's errors: mass (kg) and its z-score; com (m) across the unseen directions
    (what the readings determine; NaN where the mass was too small for a com) and each
    identified component's z-score."""
    com, est = np.array(r["com"]), np.array(r["est_com"])
    d = est - com
    for u in np.array(r["unobservable"]).reshape(-1, 3):
        d = d - (d @ u) * u
    ident = np.array(r["identified"])
    std = np.array([np.nan if s is None else s for s in r["com_std"]])
    return {
        "mass": r["est_mass"] - r["mass"],
        "mass_z": (r["est_mass"] - r["mass"]) / r["mass_std"],
        "com_seen": float(np.linalg.norm(d))
        if r["est_mass"] > MASS_SIGMAS * r["mass_std"]
        else math.nan,
        "com_z": np.abs((est - com)[ident] / std[ident]).tolist(),
    }


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


def _names(rows: list[dict]) -> list[str]:
    """The scenarios in the order they ran."""
    return list(dict.fromkeys(r["scenario"] for r in rows))


def summary(rows: list[dict], scenarios: dict[str, dict]) -> dict[str, dict[str, float]]:
    """scenario -> its figures (the table's columns); ``scenarios``: run.json's settings."""
    out = {}
    for name in _names(rows):
        mine = [r for r in rows if r["scenario"] == name]
        done = [r for r in mine if r["reachable"]]
        ok = [r for r in done if r["status"] == "ok"]
        errs = [errors(r) for r in ok]
        mass = np.abs([e["mass"] for e in errs])
        com = np.array([e["com_seen"] for e in errs if math.isfinite(e["com_seen"])])
        com_z = np.concatenate([e["com_z"] for e in errs] + [np.zeros(0)])
        out[name] = {
            "goals": len(mine),
            "trials": len(done),
            "refused": len(done) - len(ok),
            "holds_wrong": sum(r["holds"] != scenarios[name]["poses"] for r in done),
            "identified": float(np.mean([sum(r["identified"]) for r in ok])) if ok else math.nan,
            "mass_p50_g": 1e3 * _pct(mass, 50),
            "mass_p95_g": 1e3 * _pct(mass, 95),
            "mass_max_g": 1e3 * (mass.max() if len(mass) else math.nan),
            "mass_std_p50_g": 1e3 * _pct(np.array([r["mass_std"] for r in ok]), 50),
            "mass_cover": 100.0 * np.mean([abs(e["mass_z"]) <= COVERAGE_SIGMAS for e in errs])
            if errs
            else math.nan,
            "com_p50_mm": 1e3 * _pct(com, 50),
            "com_p95_mm": 1e3 * _pct(com, 95),
            "com_cover": 100.0 * float(np.mean(com_z <= COVERAGE_SIGMAS))
            if len(com_z)
            else math.nan,
            "residual_p50_n": _pct(np.array([r["residual_rms"] for r in ok]), 50),
            "time_p50_ms": _pct(np.array([r["time_ms"] for r in done]), 50),
        }
    return out


def _cell(x: float, fmt: str) -> str:
    return "-" if not math.isfinite(x) else format(x, fmt)


def format_table(meta: dict, rows: list[dict]) -> str:
    s = summary(rows, meta["scenarios"])
    lines = [
        "# assembler bench payload-id",
        "",
        f"Command: `{meta['command']}`",
        "",
        f"{meta['machine']} {meta['where']}; wall time {meta['wall_time_s']:.0f} s; goals: "
        f"the first {meta['n']} Uniform goals (seed {meta['seed']}), each with its two tilts "
        "about horizontal axes (`identification_goals`), solved by OPT (one same-SP start, "
        f"payload {meta['payload_kg']:g} kg); a trial needs every pose it holds valid. "
        f"Payloads: mass uniform in [{MASS_RANGE[0]:g}, {MASS_RANGE[1]:g}] kg, centre of mass "
        "uniform in "
        + ", ".join(f"{a} [{lo:g}, {hi:g}]" for a, (lo, hi) in zip("xyz", COM_BOX))
        + " m (end-effector frame). A simulated "
        f"recording at {RATE:g} Hz (lengths on a {1e6 * LENGTH_WIRE:g} um wire, forces on a "
        f"{1e3 * FORCE_WIRE:g} mN one, linear moves at velocity_max between holds) through "
        "`held_poses` and `identify_payload` against the configured description. Raw rows: "
        f"{ROWS} (one per scenario and goal). Rebuild: `assembler bench report <this folder>`.",
        "",
        "Mass error |estimate - truth| (g) and centre-of-mass error across the unseen "
        "directions (mm; the whole error where every direction is seen), over the trials "
        "not refused; com axes identified: the mean count of end-effector axes whose com "
        f"component was identified; covered: errors within {COVERAGE_SIGMAS:g} stated sigma "
        "(95 % if the sigmas are honest; com: per identified component); holds wrong: "
        "trials where the recording did not give one hold per pose; time: held_poses + "
        "identify_payload.",
        "",
        "| Scenario | Trials | Refused | Holds wrong | Com axes identified (of 3) | "
        "Mass p50 / p95 / max g | Mass sigma p50 g | Mass covered % | Com p50 / p95 mm | "
        "Com covered % | Residual RMS p50 N | Time p50 ms |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, v in s.items():
        title = meta["scenarios"][name]["title"]
        lines.append(
            f"| {name}: {title} | {v['trials']} of {v['goals']} | {v['refused']} | "
            f"{v['holds_wrong']} | {_cell(v['identified'], '.2f')} | "
            f"{_cell(v['mass_p50_g'], '.2f')} / {_cell(v['mass_p95_g'], '.2f')} / "
            f"{_cell(v['mass_max_g'], '.2f')} | {_cell(v['mass_std_p50_g'], '.2f')} | "
            f"{_cell(v['mass_cover'], '.1f')} | {_cell(v['com_p50_mm'], '.2f')} / "
            f"{_cell(v['com_p95_mm'], '.2f')} | {_cell(v['com_cover'], '.1f')} | "
            f"{_cell(v['residual_p50_n'], '.3f')} | {_cell(v['time_p50_ms'], '.1f')} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], out_dir: Path) -> list[Path]:
    """Mass and com errors per scenario (box plots, log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = _names(rows)
    mass, com = [], []
    for name in names:
        errs = [errors(r) for r in rows if r["scenario"] == name and r.get("status") == "ok"]
        mass.append([max(1e3 * abs(e["mass"]), 1e-4) for e in errs])
        com.append([max(1e3 * e["com_seen"], 1e-4) for e in errs if math.isfinite(e["com_seen"])])
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    for ax, data, label in (
        (axes[0], mass, "|mass error| (g)"),
        (axes[1], com, "centre-of-mass error across unseen directions (mm)"),
    ):
        kept = [(n, d) for n, d in zip(names, data) if d]
        ax.boxplot([d for _, d in kept], whis=(5, 95), showfliers=True, flierprops={"ms": 2})
        ax.set_xticks(range(1, len(kept) + 1), [n for n, _ in kept], rotation=35, ha="right")
        ax.set_yscale("log")
        ax.set(ylabel=label, title=f"{label.split(' (')[0]}: whiskers 5-95 %")
        ax.grid(True, which="both", axis="y", alpha=0.3)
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
    """The study on the first n Uniform goals, their OPT poses solved where ``where`` says;
    run.json carries each scenario's settings, so the rows keep their meaning."""
    out_dir.mkdir(parents=True, exist_ok=True)
    start = raw.started()
    with batch.connect(where) as cluster:
        rows = run(config, n, seed, cluster, data_dir)
    scenarios = {name: dataclasses.asdict(sc) for name, sc in SCENARIOS.items()}
    facts = dict(n=n, seed=seed, scenarios=scenarios, raw_offset_n=RAW_OFFSET)
    meta = raw.run_meta("payload_id", command, where.describe(), start, config, **facts)
    raw.save_run(out_dir, meta, ROWS, rows, TABLE, format_table, plot)
    return 0
