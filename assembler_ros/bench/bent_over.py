"""``assembler bench bent-over``: the paper's Figure 9, a swing between opposite bent-over poses.

What: the demo's bent-over goal (``same_sp.BENT_OVER_GOAL``, end effector facing down beside
the base) to its opposite (:func:`opposite_goal`), planned with the trust region at the
Figure 9 settings of Section 5.3 (eps_pos 0.2 m, eps_rot pi/3, lambda_force 0.04, hence
lambda_pose 0.96, lambda_avg 0.05; iteration budget, restarts and reversed try as
``TrustRegionSettings``' defaults) and, for comparison, with the naive method (4.1), both
between the same two OPT endpoints. The Assembler is the package's configured one
(config/assembler.yaml through ``load_config``), not the paper's thin-plated SP, which we do
not have; its payload (5 kg at the end effector) is the caption's.

How: OPT (``multistart.solve``: one same-SP start, with the planner's endpoint angle margin)
gives both end stacks; ``planner.plan`` then runs each method from the start stack to the end
stack, so its planning time leaves out the endpoints' OPT (reported apart). Every dense
waypoint becomes one row of ``waypoints.jsonl.gz``: its time on the timed trajectory, max
|leg force|, the largest global-frame plate distance to the path's last pose ((26): plates
1..N, m) and the plate poses; a first row of kind "header" holds the run's scalar facts
(settings, statuses, metrics, times, the joint tables that draw the legs). ``results.md`` and
``fig9_bent_over.png`` are built from those rows alone (:func:`summary_from_rows`,
:func:`figure_from_rows`), so either can be rebuilt from the file.
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import sys
from pathlib import Path

import numpy as np

from assembler_ros.bench import raw
from assembler_ros.core.chain import plates_from_taa, plates_to_taa
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.methods import Method
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions, OptResult
from assembler_ros.core.planner import PlanResult, PlanSettings, PlanStatus, plan
from assembler_ros.core.same_sp import BENT_OVER_GOAL
from assembler_ros.core.trajectory import plate_distance
from assembler_ros.core.transforms import (
    apply,
    inverse,
    make_transform,
    rot_z,
    taa_to_transform,
    transform_to_taa,
)
from assembler_ros.core.trust_region import TrustRegionSettings
from assembler_ros.plotting import Progress, draw_progress, save_figure

#: The paper's Figure 9 trust-region settings (Section 5.3); lambda_pose = 1 - lambda_force.
FIG9_TRUST = TrustRegionSettings(
    eps_pos=0.2, eps_rot=math.pi / 3, lambda_force=0.04, lambda_avg=0.05
)
METHODS = (Method.TRUST.value, Method.NAIVE.value)  # the figure's solid and dashed lines
LINE_STYLES = {Method.TRUST.value: "-", Method.NAIVE.value: "--"}
LABELS = {Method.TRUST.value: "trust region", Method.NAIVE.value: "naive"}
SNAPSHOTS = 7  # stacks drawn along the trust-region motion in the 3-D view
# The swing runs along y: look at it from beside the +x axis, a little above.
VIEW_ELEVATION, VIEW_AZIMUTH = 18.0, -28.0  # deg
PRINT_ZERO = 5e-5  # m and rad: half the last digit results.md prints
WAYPOINTS = "waypoints.jsonl.gz"
RESULTS = "results.md"
FIGURE = "fig9_bent_over.png"


def opposite_goal(goal_taa: np.ndarray) -> np.ndarray:
    """(6,) TAA [m, rad]: the goal turned 180 deg about the base z axis, Rz T Rz^T.

    Turning the whole bent-over stack about the base axis turns every SP's relative pose
    alike (conjugation by Rz(pi)), so the position and the rotation axis both turn:
    p' = Rz p (x -> -x, y -> -y), r' = Rz r, and the end effector keeps its attitude relative
    to the stack that carries it: the same-SP stack of four 45 deg tilts about x becomes one
    of four 45 deg tilts about -x. Turning the goal frame alone (Rz T) would also twist the
    end effector 180 deg about its own axis, a different pose, which OPT reaches only over
    f_max. Neither is an exact symmetry of the Assembler (each SP's joint pattern has 3-fold,
    not 2-fold, symmetry), so the two endpoints' forces differ.
    """
    T_turn = make_transform(rot_z(math.pi), np.zeros(3))
    return transform_to_taa(T_turn @ taa_to_transform(goal_taa) @ inverse(T_turn))


@dataclasses.dataclass(frozen=True)
class BentOverRun:
    """start_goal, end_goal: (6,) TAA end-effector goals [m, rad], base frame; start, end:
    OPT at each; plans: method ("trust", "naive") -> its plan from start to end."""

    start_goal: np.ndarray
    end_goal: np.ndarray
    start: OptResult
    end: OptResult
    plans: dict[str, PlanResult]


def run(config: AssemblerConfig) -> BentOverRun:
    """Both endpoints by OPT, then the trust-region and the naive plan between them."""
    start_goal = np.array(BENT_OVER_GOAL)
    end_goal = opposite_goal(start_goal)
    options = OptOptions(cosine_margin=FIG9_TRUST.cosine_margin)  # as the planner's endpoints
    start, end = (solve(config, PoseRequest(g, options=options)) for g in (start_goal, end_goal))
    plans = {
        m: plan(
            config,
            end_goal,
            start.report.T_base_plate,
            PlanSettings(method=m, trust=FIG9_TRUST),
            goal_plates=end.report.T_base_plate,
        )
        for m in METHODS
    }
    return BentOverRun(start_goal, end_goal, start, end, plans)


def rows_of(config: AssemblerConfig, result: BentOverRun) -> list[dict]:
    """The header row, then one row per waypoint per method (plain JSON types only)."""

    def endpoint(o: OptResult) -> dict:
        return {"status": o.status.value, "max_force": o.max_force, "solve_time": o.solve_time}

    def summary(p: PlanResult) -> dict:
        return {
            "status": p.status.value,
            "reason": p.reason,
            "planning_time": p.planning_time,
            "trust_iterations": p.trust_iterations,
            "duration": None if p.timing is None else p.timing.duration,
            "planned": None
            if p.planned_metrics is None
            else dataclasses.asdict(p.planned_metrics),
            "every_waypoint": None if p.metrics is None else dataclasses.asdict(p.metrics),
        }

    header = {
        "kind": "header",
        "start_goal": result.start_goal.tolist(),
        "end_goal": result.end_goal.tolist(),
        "force_max": config.force_max,
        "payload_mass": config.payload_mass,
        "trust_settings": dataclasses.asdict(FIG9_TRUST),
        "start": endpoint(result.start),
        "end": endpoint(result.end),
        "plans": {m: summary(p) for m, p in result.plans.items()},
        # per SP, (6, 3) m: bottom joints in plate i's frame, top joints in plate i + 1's
        "joints": [
            {"bottom": sp.joints_bottom.tolist(), "top": sp.joints_top.tolist()}
            for sp in config.sps
        ],
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
    }
    rows = [header]
    for m, p in result.plans.items():
        if p.path is None:
            continue
        last = p.path.reports[-1].T_base_plate
        for k, r in enumerate(p.path.reports):
            rows.append(
                {
                    "kind": "waypoint",
                    "method": m,
                    "index": k,
                    "time": None if p.timing is None else float(p.timing.times[k]),  # s
                    "max_force": r.max_force,  # N
                    "distance": plate_distance(r.T_base_plate, last)[0],  # m, (26)
                    "valid": r.valid,
                    "plates": plates_to_taa(r.T_base_plate).tolist(),  # (N + 1, 6) TAA
                }
            )
    return rows


def _split(rows: list[dict]) -> tuple[dict, dict[str, list[dict]]]:
    """(header, method -> its waypoint rows in order)."""
    header = next(r for r in rows if r["kind"] == "header")
    by_method: dict[str, list[dict]] = {m: [] for m in header["plans"]}
    for r in rows:
        if r["kind"] == "waypoint":
            by_method[r["method"]].append(r)
    return header, by_method


def _vector(v: list[float]) -> str:
    # round-off below the last digit shown prints as 0.0000, not -0.0000
    return "[" + ", ".join(f"{x if abs(x) >= PRINT_ZERO else 0.0:.4f}" for x in v) + "]"


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def summary_from_rows(rows: list[dict], command: str) -> str:
    """results.md from the rows of waypoints.jsonl.gz and the command line, nothing else."""
    header, by_method = _split(rows)
    s, plans = header["trust_settings"], header["plans"]
    start, end = header["start"], header["end"]
    lines = [
        "# assembler bench bent-over: the paper's Figure 9",
        "",
        f"Command: `{command}`",
        "",
        "Bent-over to opposite bent-over. End-effector goals (TAA: x y z m, rotation vector "
        f"rad, base frame): start {_vector(header['start_goal'])}, end "
        f"{_vector(header['end_goal'])} (the start turned 180 deg about the base z axis, "
        "Rz T Rz^T). Geometry: the package's configured Assembler (config/assembler.yaml), "
        "not the paper's thin-plated SP, which we do not have; payload "
        f"{header['payload_mass']:g} kg at the end effector; f_max {header['force_max']:.1f} N.",
        "",
        f"Trust region at the paper's Figure 9 settings: eps_pos {s['eps_pos']:g} m, eps_rot "
        f"{math.degrees(s['eps_rot']):.0f} deg, lambda_force {s['lambda_force']:g} "
        f"(lambda_pose {1 - s['lambda_force']:g}), lambda_avg {s['lambda_avg']:g}; "
        f"k_max {s['max_steps']}, n_max_stag {s['max_stagnations']}, {s['restarts']} "
        f"restarts, reversed try {_yes(s['try_reverse'])}.",
        "",
        "Endpoints by OPT (one same-SP start): start "
        f"{start['status']}, max |leg force| {start['max_force']:.1f} N "
        f"({start['solve_time']:.2f} s); end {end['status']}, {end['max_force']:.1f} N "
        f"({end['solve_time']:.2f} s).",
        "",
        "| | " + " | ".join(LABELS[m] for m in plans) + " |",
        "| --- |" + " ---: |" * len(plans),
    ]

    def row(name: str, cell) -> None:
        lines.append(f"| {name} | " + " | ".join(cell(m) for m in plans) + " |")

    def along(m: str, fmt) -> str:
        wp = by_method[m]
        return fmt(wp) if wp else "-"

    def metric(m: str, which: str, fmt) -> str:
        metrics = plans[m][which]
        return "-" if metrics is None else fmt(metrics)

    row("status", lambda m: plans[m]["status"])
    row("planner's reason", lambda m: plans[m]["reason"])
    row("waypoints", lambda m: str(len(by_method[m])))
    row(
        "timed duration",
        lambda m: "-" if plans[m]["duration"] is None else f"{plans[m]['duration']:.1f} s",
    )
    row(
        "max \\|leg force\\| along the path (every waypoint)",
        lambda m: along(m, lambda wp: f"{max(r['max_force'] for r in wp):.1f} N"),
    )
    row(
        "max \\|leg force\\| over the planned poses (the paper's count)",
        lambda m: metric(m, "planned", lambda x: f"{x['max_force']:.1f} N"),
    )
    row(
        "endpoint max \\|leg force\\|, start / end",
        lambda m: along(m, lambda wp: f"{wp[0]['max_force']:.1f} / {wp[-1]['max_force']:.1f} N"),
    )
    row(
        "max plate distance to the end pose, at the start",
        lambda m: along(m, lambda wp: f"{wp[0]['distance']:.3f} m"),
    )
    for flag, name in (("behaved", "behaved"), ("force_valid", "force-valid")):
        row(
            f"{name}, planned poses / every waypoint",
            lambda m, flag=flag: (
                metric(m, "planned", lambda x: _yes(x[flag]))
                + " / "
                + metric(m, "every_waypoint", lambda x: _yes(x[flag]))
            ),
        )
    row(
        "motion energy (every waypoint)",
        lambda m: metric(m, "every_waypoint", lambda x: f"{x['energy']:.1f} J"),
    )
    row(
        "trust-region step problems solved (all restarts)",
        lambda m: str(plans[m]["trust_iterations"]) if m == Method.TRUST.value else "-",
    )
    row(
        "planning time (endpoints' OPT not included)",
        lambda m: f"{plans[m]['planning_time']:.2f} s",
    )
    lines += [
        "",
        "Planned poses: the trust-region iterates, or the naive method's waypoints (Section "
        "5.3 counts these); every waypoint: the dense path the robot follows, at most 5 mm "
        "of leg motion apart. Behaved: mid-path max force <= the endpoints'; force-valid: "
        "every waypoint within f_max (or behaved with an endpoint over it). Plate distance: "
        "max over plates 1..N of the global-frame distance to the path's last pose (26).",
        "",
        f"Times: wall clock, one run, on {header['machine']}; the trust region's includes "
        "building its step NLP (CasADi), as the first trust-region plan in a process does. "
        f"Raw rows: {WAYPOINTS} (a "
        'header row, kind "header", with these facts; then one row per waypoint per '
        f"method). Figure: {FIGURE}.",
    ]
    return "\n".join(lines) + "\n"


def _clock(waypoints: list[dict]) -> tuple[np.ndarray, bool]:
    """(K,) the waypoints' times (s) on a timed path, else their indices; and whether timed."""
    timed = waypoints[-1]["time"] is not None and waypoints[-1]["time"] > 0
    return np.array([r["time"] if timed else r["index"] for r in waypoints], dtype=float), timed


def figure_from_rows(rows: list[dict], path: Path) -> Path:
    """fig9_bent_over.png from the rows alone: left, the stack at SNAPSHOTS evenly timed
    points of the trust-region motion (3-D, m); right, max |leg force| and max plate
    distance to the end pose along both motions (trust region solid, naive dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    header, by_method = _split(rows)
    fig = plt.figure(figsize=(16, 7))
    grid = fig.add_gridspec(1, 2, width_ratios=(1.15, 1))
    ax3 = fig.add_subplot(grid[0], projection="3d")
    shown = next((m for m in METHODS if by_method.get(m)), None)
    if shown is not None:
        _draw_stacks(fig, ax3, by_method[shown], header["joints"], LABELS[shown])
    ax = fig.add_subplot(grid[1])
    curves = []
    for m, wp in by_method.items():
        if not wp:
            continue
        t, timed = _clock(wp)
        length = f"T = {t[-1]:.1f} s" if timed else f"{len(wp)} waypoints"
        curves.append(
            Progress(
                t / t[-1] if t[-1] > 0 else t,  # a lone waypoint stays at 0
                np.array([r["max_force"] for r in wp]),
                np.array([r["distance"] for r in wp]),
                f"{LABELS[m]} ({length})",
                LINE_STYLES[m],
            )
        )
    twin = draw_progress(ax, curves, header["force_max"], "lower left")
    # both axes from 0: the legend sits below every curve, and force dips read at scale
    ax.set_ylim(bottom=0.0)
    twin.set_ylim(bottom=0.0)
    ax.set_xlabel("progress along the motion, t / T (T: the motion's timed duration)")
    ax.set_title("max |leg force| and max plate distance to the end pose", fontsize=11)
    ax.grid(alpha=0.3)
    s = header["trust_settings"]
    fig.suptitle(
        "Bent-over to opposite bent-over (paper Figure 9), configured geometry, "
        f"{header['payload_mass']:g} kg payload; trust region eps_pos {s['eps_pos']:g} m, "
        f"eps_rot {math.degrees(s['eps_rot']):.0f} deg, lambda_force {s['lambda_force']:g}, "
        f"lambda_avg {s['lambda_avg']:g}",
        fontsize=11,
    )
    return save_figure(fig, path)


def _draw_stacks(fig, ax, waypoints: list[dict], joints: list[dict], label: str) -> None:
    """SNAPSHOTS stacks evenly spaced in time (in index when untimed), start to end in colour:
    plate centres joined, every leg a thin line from its bottom to its top joint."""
    import matplotlib.pyplot as plt

    t, timed = _clock(waypoints)
    picks = sorted({int(np.argmin(np.abs(t - u))) for u in np.linspace(t[0], t[-1], SNAPSHOTS)})
    cmap = plt.get_cmap("viridis")
    norm = plt.Normalize(t[0], t[-1])
    points = []
    for k in picks:
        plates = plates_from_taa(np.array(waypoints[k]["plates"]))
        colour = cmap(norm(t[k]))
        centres = plates[:, :3, 3]
        ax.plot(*centres.T, color=colour, lw=2.2, marker="o", ms=3.5)
        for i, sp in enumerate(joints):
            bottom = apply(plates[i], np.array(sp["bottom"]))
            top = apply(plates[i + 1], np.array(sp["top"]))
            for b, e in zip(bottom, top):
                ax.plot(*np.c_[b, e], color=colour, lw=0.45, alpha=0.6)
            points += [bottom, top]
        points.append(centres)
    # equal scale on all three axes: a cube around everything drawn
    cloud = np.vstack(points)
    mid = 0.5 * (cloud.max(axis=0) + cloud.min(axis=0))
    half = 0.5 * float(np.max(cloud.max(axis=0) - cloud.min(axis=0)))
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=VIEW_ELEVATION, azim=VIEW_AZIMUTH)
    ax.set_xlabel("x (m)", labelpad=8)
    ax.set_ylabel("y (m)", labelpad=8)
    ax.set_zlabel("z (m)", labelpad=8)
    ax.set_title(f"{label} motion: stack at {len(picks)} evenly timed points", fontsize=11)
    bar = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7, pad=0.02)
    bar.set_label(("time (s)" if timed else "waypoint") + ": start (bottom) to end (top)")


def write_outputs(
    config: AssemblerConfig, result: BentOverRun, out_dir: Path, command: str
) -> str:
    """run.json and waypoints.jsonl.gz, then results.md and the figure from them (as
    :func:`report` rebuilds them). Returns results.md's text."""
    out_dir.mkdir(parents=True, exist_ok=True)
    raw.write_meta(out_dir, {"bench": "bent_over", "command": command})
    raw.write_rows(out_dir / WAYPOINTS, rows_of(config, result))
    text, figures = report(out_dir, out_dir)
    (out_dir / RESULTS).write_text(text)
    print(f"[bench] wrote {figures[0]}", file=sys.stderr)
    return text


def report(out_dir: Path, figures_dir: Path) -> tuple[str, list[Path]]:
    """results.md's text, rebuilt from ``out_dir``'s raw files; the figure, drawn into
    ``figures_dir``."""
    rows = raw.read_rows(out_dir / WAYPOINTS)
    figures_dir.mkdir(parents=True, exist_ok=True)
    text = summary_from_rows(rows, raw.read_meta(out_dir)["command"])
    return text, [figure_from_rows(rows, figures_dir / FIGURE)]


def main(config: AssemblerConfig, out_dir: Path, command: str) -> int:
    """Plan and write the outputs to ``out_dir``. Returns 0 when the trust-region plan is
    ok, else 1 (the outputs are written either way)."""
    result = run(config)
    print(write_outputs(config, result, out_dir, command))
    return 0 if result.plans[Method.TRUST.value].status is PlanStatus.OK else 1
