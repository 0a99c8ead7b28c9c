"""``assembler rom``: the stochastic range of motion of Section 5.4, for the whole chain.

Goals: end-effector positions on concentric spheres around a centre (default the base
origin), evenly spread on each sphere (a Fibonacci lattice with as many points per m^2 on
every shell, so one alpha radius suits all of them); each position carries a nominal
orientation (the end of the circular arc that leaves the base pointing up, the shape of
equal SPs) and perturbations of it. Every goal gets SIK and OPT (one same-SP start) under
the configured payload, and OPT again for each ``--payloads`` mass. A position is
admitted by a method when any of its orientations is. Reachable volumes are alpha
shapes of the admitted positions (:func:`alpha_shape`). Choices and formats:
msg_docs/rom.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import Delaunay, QhullError
from tqdm import tqdm

from assembler_ros import batch
from assembler_ros.core.checks import finite_array, is_finite_number
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.fk import forward_kinematics
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import matrix_to_rotvec, rotvec_to_matrix, taa_to_transform

ON_AXIS_TOL = 1e-12  # m off the z axis: no rotation axis to speak of, the nominal orientation
MIN_SHELL_POINTS = 4  # the innermost shells still get a tetrahedron's worth
# default alpha radius, in sample spacings: joins neighbours, keeps holes wider than that
ALPHA_SPACINGS = 1.5
ROWS, SUMMARY_JSON, SUMMARY_MD = "rom.jsonl", "summary.json", "summary.md"


@dataclasses.dataclass(frozen=True)
class RomSettings:
    """shells: concentric spheres; points: on the outermost one (inner shells in
    proportion to their area); orientations: per position, the nominal one first;
    perturbation: rad, the other orientations' angle from the nominal one;
    centre: (3,) m, base frame; radius: m, outermost shell (None: the whole reach, see
    :func:`outer_radius`); alpha: m, alpha radius (None: ALPHA_SPACINGS sample spacings);
    payloads: kg, OPT repeated for each."""

    shells: int = 6
    points: int = 300
    orientations: int = 3
    perturbation: float = 0.35
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float | None = None
    alpha: float | None = None
    payloads: tuple[float, ...] = ()
    locks: LegLocks = LegLocks()  # failed legs held at their lengths in every SIK and OPT pose

    def check(self) -> None:
        """Raise ValueError naming the option for a setting that makes no ROM."""
        for name in ("shells", "points", "orientations"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name}: need at least 1, got {getattr(self, name)}")
        if not (is_finite_number(self.perturbation) and self.perturbation >= 0):
            raise ValueError(
                f"--perturbation: need a finite angle >= 0 rad, got {self.perturbation}"
            )
        if finite_array(self.centre, (3,)) is None:
            raise ValueError(f"--centre: need 3 finite numbers (m), got {list(self.centre)}")
        for name in ("radius", "alpha"):
            v = getattr(self, name)
            if v is not None and not (is_finite_number(v) and v > 0):
                raise ValueError(f"--{name}: need a finite length > 0 m, got {v}")
        for m in self.payloads:
            if not (is_finite_number(m) and m >= 0):
                raise ValueError(f"--payloads: need finite masses >= 0 kg, got {m}")


@dataclasses.dataclass(frozen=True)
class RomGoal:
    """index: row index; goal: (6,) TAA, base frame [m, rad]; shell: m, its sphere's
    radius; position: index of its position; orientation: 0 nominal, then perturbed."""

    index: int
    goal: np.ndarray
    shell: float
    position: int
    orientation: int


# --- goals ---------------------------------------------------------------------


def full_extension_radius(config: AssemblerConfig) -> float:
    """m: N times an SP's top-plate offset with every leg at L_max, the straight stack's
    height. No valid SP pose reaches further (its lengths bound |p|), so no end-effector
    position lies further from the base origin."""
    T = forward_kinematics(config.sp(0), np.full(6, config.length_max)).T_bottom_top
    return config.num_sps * float(np.linalg.norm(T[:3, 3]))


def outer_radius(config: AssemblerConfig, settings: RomSettings) -> float:
    """m: the given radius, else one that puts the whole reach inside the outermost shell."""
    if settings.radius is not None:
        return settings.radius
    return full_extension_radius(config) + float(np.linalg.norm(settings.centre))


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) unit vectors evenly spread over the sphere (Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    s = np.sqrt(1.0 - z * z)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def shells(settings: RomSettings, radius: float) -> list[tuple[float, np.ndarray]]:
    """[(r, (n, 3) positions m), ...]: shell k at r = radius k / shells, with
    points (r / radius)^2 points (at least MIN_SHELL_POINTS)."""
    out = []
    centre = np.asarray(settings.centre, dtype=float)
    for k in range(1, settings.shells + 1):
        r = radius * k / settings.shells
        n = max(MIN_SHELL_POINTS, round(settings.points * (k / settings.shells) ** 2))
        out.append((r, centre + r * fibonacci_sphere(n)))
    return out


def sample_spacing(settings: RomSettings, radius: float) -> float:
    """m: the larger of the shell step and the point spacing on a shell."""
    return max(radius / settings.shells, radius * math.sqrt(4 * math.pi / settings.points))


def nominal_rotvec(position: np.ndarray) -> np.ndarray:
    """(3,) rad: the end orientation of the circular arc from the base (tangent +z) to
    ``position``: z turned by twice its angle to the position, about z x position."""
    p = np.asarray(position, dtype=float)
    axis = np.cross([0.0, 0.0, 1.0], p)
    s = np.linalg.norm(axis)
    if s < ON_AXIS_TOL:  # on the z axis: straight up (or down, where nothing is reachable)
        return np.zeros(3)
    return axis / s * 2.0 * math.atan2(s, p[2])


def _compose_rotvec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vector of R(a) R(b)."""
    return matrix_to_rotvec(rotvec_to_matrix(a) @ rotvec_to_matrix(b))


def rom_goals(config: AssemblerConfig, settings: RomSettings) -> list[RomGoal]:
    """Every goal in row order: shell by shell, position by position, nominal orientation first."""
    offsets = np.vstack(
        [np.zeros((1, 3)), settings.perturbation * fibonacci_sphere(settings.orientations - 1)]
    )
    goals: list[RomGoal] = []
    position = 0
    for r, points in shells(settings, outer_radius(config, settings)):
        for p in points:
            nominal = nominal_rotvec(p)
            for j, d in enumerate(offsets):
                rv = nominal if j == 0 else _compose_rotvec(nominal, d)
                goals.append(RomGoal(len(goals), np.concatenate([p, rv]), r, position, j))
            position += 1
    return goals


# --- one goal (a batch task) -----------------------------------------------------


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def payload_key(mass: float) -> str:
    """The JSON key of a payload mass in kg."""
    return f"{mass:g}"


def evaluate_goal(
    config: AssemblerConfig, item: tuple[np.ndarray, tuple[float, ...], LegLocks]
) -> dict:
    """A batch task: (goal (6,), payloads kg, locked legs) -> the row of msg_docs/rom.md
    without its index, shell and position (the caller knows them). With locks, SIK (which
    cannot honour them) is valid only where its stack happens to keep them."""
    goal, payloads, locks = item
    T_goal = taa_to_transform(goal)
    plates = sik_init(config, goal).T_base_plate
    sik = evaluate(config, plates, T_goal)
    if locks.broken(config.num_sps, sik.leg_lengths):
        sik = dataclasses.replace(sik, valid=False, force_valid=False)
    request = PoseRequest(goal, options=OptOptions(locks=locks))
    opt = solve(config, request)
    row: dict[str, Any] = {
        "sik": {
            "valid": sik.valid,
            "force_valid": sik.force_valid,
            "max_force": _number(sik.max_force),
        },
        "opt": {
            "status": opt.status.value,
            "valid": opt.report.valid,
            "force_valid": opt.report.force_valid,
            "max_force": _number(opt.max_force),
        },
        "opt_by_payload": {},
        "sik_by_payload": {},
        "locked_legs": locks.names(config.num_sps),
    }
    for m in payloads:
        cfg = batch.worker_config(config.replace(payload_mass=m))
        r = opt if m == config.payload_mass else solve(cfg, request)
        s = evaluate(cfg, plates, T_goal)
        if not sik.valid:
            s = dataclasses.replace(s, force_valid=False)
        row["opt_by_payload"][payload_key(m)] = {
            "status": r.status.value,
            "force_valid": r.report.force_valid,
            "max_force": _number(r.max_force),
        }
        row["sik_by_payload"][payload_key(m)] = {
            "force_valid": s.force_valid,
            "max_force": _number(s.max_force),
        }
    return row


# --- alpha shapes ----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class AlphaShape:
    """volume: m^3, of the alpha complex; faces: (F, 3) indices into the points, its
    boundary triangles; radius: m, the alpha radius."""

    volume: float
    faces: np.ndarray
    radius: float


def alpha_shape(points: np.ndarray, radius: float) -> AlphaShape:
    """The alpha shape of (n, 3) points: the Delaunay tetrahedra (Qhull, scipy.spatial)
    whose circumsphere is smaller than ``radius`` (alphashape's alpha = 1 / radius).

    The volume is the sum of the kept tetrahedra, exact for the complex whatever its
    boundary looks like (a mesh volume would need a watertight surface).
    """
    points = np.asarray(points, dtype=float)
    empty = AlphaShape(0.0, np.zeros((0, 3), dtype=int), radius)
    if len(points) < 4:
        return empty
    try:
        simplices = Delaunay(points).simplices
    except QhullError:  # all on a plane or a line: no volume
        return empty
    a, b, c, d = (points[simplices[:, i]] for i in range(4))
    u, v, w = b - a, c - a, d - a
    det = np.einsum("ij,ij->i", u, np.cross(v, w))
    num = (
        (u * u).sum(1)[:, None] * np.cross(v, w)
        + (v * v).sum(1)[:, None] * np.cross(w, u)
        + (w * w).sum(1)[:, None] * np.cross(u, v)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        circumradius = np.linalg.norm(num, axis=1) / (2.0 * np.abs(det))
    keep = np.isfinite(circumradius) & (circumradius < radius)
    if not keep.any():
        return empty
    kept = simplices[keep]
    faces = np.sort(
        np.concatenate(
            [kept[:, [0, 1, 2]], kept[:, [0, 1, 3]], kept[:, [0, 2, 3]], kept[:, [1, 2, 3]]]
        ),
        axis=1,
    )
    unique, counts = np.unique(faces, axis=0, return_counts=True)
    return AlphaShape(float(np.abs(det[keep]).sum() / 6.0), unique[counts == 1], radius)


# --- summary -----------------------------------------------------------------------


def _admitted(rows: list[dict], n_positions: int, test) -> np.ndarray:
    """(n_positions,) bool: a position is admitted when any of its goals passes ``test``."""
    out = np.zeros(n_positions, dtype=bool)
    for r in rows:
        if test(r):
            out[r["position"]] = True
    return out


def admitted_sets(
    rows: list[dict], n_positions: int, payloads: tuple[float, ...], configured: float
) -> dict[str, np.ndarray]:
    """Method name -> (n_positions,) admitted mask: ``sik_valid``, ``opt_valid``,
    ``sik_force_valid`` and ``opt_force_valid`` under the configured payload, then
    ``sik_force_valid@<kg>`` and ``opt_force_valid@<kg>`` per payload."""
    sets = {
        "sik_valid": _admitted(rows, n_positions, lambda r: r["sik"]["valid"]),
        "opt_valid": _admitted(rows, n_positions, lambda r: r["opt"]["valid"]),
        "sik_force_valid": _admitted(rows, n_positions, lambda r: r["sik"]["force_valid"]),
        "opt_force_valid": _admitted(rows, n_positions, lambda r: r["opt"]["force_valid"]),
    }
    for m in payloads:
        key = payload_key(m)
        sets[f"sik_force_valid@{key}"] = _admitted(
            rows, n_positions, lambda r, key=key: r["sik_by_payload"][key]["force_valid"]
        )
        sets[f"opt_force_valid@{key}"] = _admitted(
            rows, n_positions, lambda r, key=key: r["opt_by_payload"][key]["force_valid"]
        )
    sets[f"sik_force_valid@{payload_key(configured)}"] = sets["sik_force_valid"]
    sets[f"opt_force_valid@{payload_key(configured)}"] = sets["opt_force_valid"]
    return sets


def summarise(
    config: AssemblerConfig,
    settings: RomSettings,
    goals: list[RomGoal],
    rows: list[dict],
    command: str,
    wall_time: float,
) -> tuple[dict, dict[str, np.ndarray], dict[str, AlphaShape], np.ndarray]:
    """(summary.json document, admitted masks, alpha shapes by method, (P, 3) positions)."""
    radius = outer_radius(config, settings)
    alpha = settings.alpha or ALPHA_SPACINGS * sample_spacing(settings, radius)
    n_pos = goals[-1].position + 1
    positions = np.zeros((n_pos, 3))
    for g in goals:
        positions[g.position] = g.goal[:3]
    sets = admitted_sets(rows, n_pos, settings.payloads, config.payload_mass)
    hulls = {name: alpha_shape(positions[mask], alpha) for name, mask in sets.items()}
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["opt"]["status"]] = statuses.get(r["opt"]["status"], 0) + 1
    goal_counts = {
        f"{method}_{flag}": sum(bool(r[method][flag]) for r in rows)
        for method in ("sik", "opt")
        for flag in ("valid", "force_valid")
    }
    masses = sorted(set(settings.payloads) | {config.payload_mass})
    curve = [
        {
            "payload_kg": m,
            "sik_force_valid_positions": int(sets[f"sik_force_valid@{payload_key(m)}"].sum()),
            "opt_force_valid_positions": int(sets[f"opt_force_valid@{payload_key(m)}"].sum()),
            "sik_force_valid_m3": hulls[f"sik_force_valid@{payload_key(m)}"].volume,
            "opt_force_valid_m3": hulls[f"opt_force_valid@{payload_key(m)}"].volume,
        }
        for m in masses
    ]
    origin_dist = np.linalg.norm(positions, axis=1)
    nearest = (
        float(origin_dist[sets["opt_valid"]].min()) if sets["opt_valid"].any() else float("nan")
    )
    summary = {
        "command": command,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "wall_time_s": wall_time,
        "payload_kg": config.payload_mass,
        "force_max_n": config.force_max,
        "locked_legs": settings.locks.names(config.num_sps),
        "sampling": {
            "centre_m": list(settings.centre),
            "radii_m": [r for r, _ in shells(settings, radius)],
            "points_per_shell": [len(p) for _, p in shells(settings, radius)],
            "orientations": settings.orientations,
            "perturbation_rad": settings.perturbation,
            "positions": n_pos,
            "goals": len(goals),
            "spacing_m": sample_spacing(settings, radius),
        },
        "alpha_radius_m": alpha,
        "alphashape_alpha_per_m": 1.0 / alpha,
        "goals": {**goal_counts, "opt_status": statuses},
        "positions": {name: int(mask.sum()) for name, mask in sets.items() if "@" not in name},
        "volumes_m3": {name: hulls[name].volume for name in sets if "@" not in name},
        "sampled_ball_m3": 4.0 / 3.0 * math.pi * radius**3,
        "payload_curve": curve,
        "nearest_opt_valid_m": _number(nearest),
        "claims": _claims(hulls, curve, nearest, radius / settings.shells),
    }
    return summary, sets, hulls, positions


def _claims(
    hulls: dict[str, AlphaShape], curve: list[dict], nearest: float, inner: float
) -> list[dict]:
    """The paper's claims about the range of motion, each beside what this run found."""
    sik, opt = hulls["sik_force_valid"].volume, hulls["opt_force_valid"].volume
    return [
        {
            "claim": "Fig. 12: a hole in the middle; "
            "short end-effector positions are not reachable",
            "ours": f"nearest OPT-valid position {nearest:.3f} m from the base origin "
            f"(innermost shell {inner:.3f} m)",
            "holds": bool(nearest > inner),
        },
        {
            "claim": "Fig. 2A: OPT enlarges the force-valid range of motion over SIK",
            "ours": f"force-valid volume OPT {opt:.3f} m^3 vs SIK {sik:.3f} m^3",
            "holds": bool(opt > sik),
        },
        {
            "claim": "Abstract: OPT gives a greater payload capacity",
            "ours": "OPT force-valid volume >= SIK's at every payload: "
            + ", ".join(
                f"{c['payload_kg']:g} kg "
                f"{c['opt_force_valid_m3']:.3f} vs {c['sik_force_valid_m3']:.3f}"
                for c in curve
            ),
            "holds": all(c["opt_force_valid_m3"] >= c["sik_force_valid_m3"] for c in curve),
        },
    ]


def format_summary(s: dict) -> str:
    """summary.md: the counts, volumes and claims of a summary document."""
    smp = s["sampling"]
    lines = [
        "# assembler rom",
        "",
        f"Command: `{s['command']}`",
        "",
        f"Machine: {s['machine']}; wall time {s['wall_time_s']:.0f} s; "
        f"payload {s['payload_kg']:g} kg, "
        f"f_max {s['force_max_n']:g} N; locked legs: "
        + (", ".join(f"{k} at {v:.4f} m" for k, v in s.get("locked_legs", {}).items()) or "none")
        + ".",
        "",
        f"Sampling: {smp['goals']} goals = {smp['positions']} positions x "
        f"{smp['orientations']} orientations "
        f"(perturbation {smp['perturbation_rad']:g} rad); {len(smp['radii_m'])} shells about "
        f"{smp['centre_m']} m, radii {', '.join(f'{r:.3f}' for r in smp['radii_m'])} m, "
        f"points {smp['points_per_shell']}; spacing {smp['spacing_m']:.3f} m. "
        f"Alpha shapes with alpha radius {s['alpha_radius_m']:.3f} m "
        f"(alphashape's alpha = {s['alphashape_alpha_per_m']:.3f} 1/m); the sampled "
        f"ball is {s['sampled_ball_m3']:.2f} m^3.",
        "",
        "| Method | Goals | Positions | Volume (m^3) |",
        "| --- | ---: | ---: | ---: |",
    ]
    for name in ("sik_valid", "opt_valid", "sik_force_valid", "opt_force_valid"):
        lines.append(
            f"| {name.replace('_', ' ')} | {s['goals'][name]} | {s['positions'][name]} | "
            f"{s['volumes_m3'][name]:.3f} |"
        )
    lines += [
        "",
        f"OPT statuses: {s['goals']['opt_status']}.",
        "",
        "Payload capacity: force-valid positions and volume per payload",
        "",
        "| Payload (kg) | SIK positions | OPT positions | SIK volume (m^3) | OPT volume (m^3) |",
        "| ---: | ---: | ---: | ---: | ---: |",
    ]
    for c in s["payload_curve"]:
        lines.append(
            f"| {c['payload_kg']:g} | {c['sik_force_valid_positions']} | "
            f"{c['opt_force_valid_positions']} | "
            f"{c['sik_force_valid_m3']:.3f} | {c['opt_force_valid_m3']:.3f} |"
        )
    lines += [
        "",
        "The paper's claims beside ours (the paper gives no ROM figures to compare numbers with)",
        "",
        "| Paper | Ours | Holds |",
        "| --- | --- | --- |",
    ]
    lines += [
        f"| {c['claim']} | {c['ours']} | {'yes' if c['holds'] else 'no'} |" for c in s["claims"]
    ]
    return "\n".join(lines) + "\n"


# --- plots ------------------------------------------------------------------------

VIEWS = (("top (x-y)", 0, 1), ("front (x-z)", 0, 2), ("side (y-z)", 1, 2))


def _views(
    axes, positions: np.ndarray, layers: list[tuple[str, np.ndarray, AlphaShape, str]]
) -> None:
    """One axis per orthogonal view: each layer's admitted points and its hull's
    boundary triangles, projected."""
    from matplotlib.collections import PolyCollection

    for ax, (title, i, j) in zip(axes, VIEWS):
        for label, mask, hull, colour in layers:
            pts = positions[mask]
            if len(hull.faces):
                tri = pts[hull.faces][:, :, [i, j]]
                ax.add_collection(
                    PolyCollection(tri, facecolor=colour, edgecolor="none", alpha=0.04)
                )
            ax.scatter(
                pts[:, i],
                pts[:, j],
                s=3,
                color=colour,
                label=f"{label}: {len(pts)} positions, {hull.volume:.2f} m^3",
            )
        ax.set(title=title, xlabel="xyz"[i] + " (m)", ylabel="xyz"[j] + " (m)", aspect="equal")
        ax.autoscale_view()
    axes[0].legend(fontsize=7, markerscale=3, loc="lower left")


def plot(
    summary: dict,
    sets: dict[str, np.ndarray],
    hulls: dict[str, AlphaShape],
    positions: np.ndarray,
    out_dir: Path,
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name, title, (a, b) in (
        (
            "fig12_rom.png",
            "Range of motion (valid poses), cf. paper Fig. 12",
            ("sik_valid", "opt_valid"),
        ),
        (
            "fig2a_force_valid_rom.png",
            f"Force-valid range of motion at {summary['payload_kg']:g} kg, cf. paper Fig. 2A",
            ("sik_force_valid", "opt_force_valid"),
        ),
    ):
        fig, axes = plt.subplots(1, 3, figsize=(15, 5))
        _views(
            axes,
            positions,
            [("OPT", sets[b], hulls[b], "tab:blue"), ("SIK", sets[a], hulls[a], "tab:orange")],
        )
        fig.suptitle(f"{title}; alpha radius {summary['alpha_radius_m']:.2f} m")
        fig.tight_layout()
        paths.append(out_dir / name)
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    curve = summary["payload_curve"]
    m = [c["payload_kg"] for c in curve]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for method, colour in (("opt", "tab:blue"), ("sik", "tab:orange")):
        axes[0].plot(
            m,
            [c[f"{method}_force_valid_m3"] for c in curve],
            "o-",
            color=colour,
            label=method.upper(),
        )
        axes[1].plot(
            m,
            [c[f"{method}_force_valid_positions"] for c in curve],
            "o-",
            color=colour,
            label=method.upper(),
        )
    axes[0].set(title="force-valid reachable volume", xlabel="payload (kg)", ylabel="m^3")
    axes[1].set(
        title="force-valid positions",
        xlabel="payload (kg)",
        ylabel=f"of {summary['sampling']['positions']}",
    )
    for ax in axes:
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out_dir / "payload_capacity.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


# --- the command --------------------------------------------------------------------


def _row(goal: RomGoal, result: dict) -> dict:
    return {
        "goal": goal.goal.tolist(),
        "shell": goal.shell,
        "position": goal.position,
        "orientation": goal.orientation,
        **result,
    }


def main(
    config: AssemblerConfig,
    settings: RomSettings,
    out_dir: Path,
    scheduler: batch.Scheduler,
    resume: bool,
    command: str,
) -> int:
    """Run (or with ``resume`` complete) the ROM into out_dir: rom.jsonl, summaries, PNGs."""
    settings.check()
    goals = rom_goals(config, settings)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / ROWS
    t0 = time.perf_counter()
    with batch.connect(scheduler) as cluster:
        out, done = batch.open_rows(path, resume)
        with out:
            keys = {payload_key(m) for m in settings.payloads}
            for k, r in done.items():
                if (
                    k >= len(goals)
                    or set(r.get("opt_by_payload", {})) != keys
                    or r.get("locked_legs", {}) != settings.locks.names(config.num_sps)
                ):
                    raise batch.BatchError(
                        f"{path}: row {k} is from other ROM settings (goals, payloads or "
                        "locked legs); "
                        f"cannot resume"
                    )
                batch.check_goal(r, goals[k].goal, str(path))
            todo = [
                (g.index, (g.goal, settings.payloads, settings.locks))
                for g in goals
                if g.index not in done
            ]
            print(
                f"[rom] {len(goals)} goals ({len(done)} already in {path}) "
                f"on {scheduler.describe()}",
                file=sys.stderr,
            )
            with tqdm(
                total=len(goals), initial=len(done), desc="rom", file=sys.stderr, leave=False
            ) as bar:
                for k, result in batch.run(cluster, evaluate_goal, config, todo):
                    batch.write_row(out, k, _row(goals[k], result))
                    bar.update(1)
    rows = [r for _, r in sorted(batch.read_rows(path).items())]
    summary, sets, hulls, positions = summarise(
        config, settings, goals, rows, command, time.perf_counter() - t0
    )
    (out_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2) + "\n")
    text = format_summary(summary)
    (out_dir / SUMMARY_MD).write_text(text)
    print(text)
    for p in plot(summary, sets, hulls, positions, out_dir):
        print(f"[rom] wrote {p}", file=sys.stderr)
    return 0
