"""``assembler bench optima``: the local optima of the paper's Section 2.5 / Figure 4.

What: the 2-SP Assembler (the configured chain cut to its first two SPs: plate masses
base, first interior plate, end effector; the configured payload) with its end effector
at p = [0, 0, 0.65] m, r = [0, 0, 0] rad, where a straight stack is impossible (each SP
would be 0.325 m tall, its legs below L_min). The only free pose is the middle plate's.
OPT (:func:`assembler_ros.core.opt.optimise`, reduced formulation, IPOPT, minimising the
max |leg force| without the f_max constraint) runs from ``starts`` random middle plates;
the converged answers are grouped into distinct local optima.

How:

- Starts: middle plate (plate 1) position ``[0, 0, 0.325] + sigma_pos * z_p`` (m; the
  midpoint of the straight base-to-goal line) and rotation vector ``sigma_rot * z_r``
  (rad), z ~ N(0, I) per component, drawn as one (starts, 6) array from
  ``numpy.random.default_rng(seed)``. The paper does not state its sigmas, so :data:`SAMPLINGS`
  runs three (0.05 m / 0.1 rad, 0.1 m / 0.25 rad, 0.2 m / 0.5 rad), each with the same
  seed: the same draws, scaled. ``"default"`` is the headline sampling.
- A start's answer is a local optimum when OPT returns a valid pose (status ``optimal``
  or ``valid_over_force_max``) and IPOPT's last run converged (``Solve_Succeeded`` or
  ``Solved_To_Acceptable_Level``): a valid pose at the iteration limit is not an optimum.
- Two optima are the same when their middle plates are within :data:`POSITION_TOL` and
  :data:`ROTATION_TOL` (both must hold), chained by single linkage (connected components of
  that relation: order-independent). Why 1e-4: IPOPT runs to a scaled KKT tolerance of 1e-8
  and constraints to 1e-10, so answers of one optimum agree to ~1e-9 m / rad from any start,
  while distinct optima lie centimetres apart; 1e-4 sits orders of magnitude from both, and
  ``results.md`` reports the counts at 10x tighter and looser tolerances, the measured
  spread inside an optimum and the closest pair of distinct optima.
- Symmetry: both SPs' joint tables are invariant under a 120 deg rotation about z (up to leg
  order), and so are the base, the goal and gravity. Conjugating a stack by Rz(120 deg)
  (every plate pose T -> Rz T Rz^T) gives a physically identical stack with the same forces,
  leg labels permuted. Optima related that way are distinct poses but one *class*; classes
  are matched within :data:`SYMMETRY_TOL`, looser because the tables are symmetric only to
  their 6 printed decimals.

Outputs of :func:`main` in ``out_dir``: ``starts.jsonl`` (a header row with the command
line, the goal, the samplings, the tolerances and the 2-SP joint tables, then one row per
start), ``results.md`` and ``fig4_local_optima.png``. ``results.md`` and the figure are pure
functions of ``starts.jsonl`` (:func:`summary_from_rows`, :func:`figure_from_rows`): the
command line they show is the header row's ``command``.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from assembler_ros.bench import raw
from assembler_ros.core.chain import plates_from_taa, plates_to_taa
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.formulation import SUCCESS
from assembler_ros.core.opt import OptStatus, optimise
from assembler_ros.core.transforms import apply, rot_z, rotvec_to_matrix

#: The paper's goal (Section 2.5): TAA [m, rad], base frame.
GOAL = (0.0, 0.0, 0.65, 0.0, 0.0, 0.0)
POSITION_TOL = 1e-4  # m: two answers are one optimum when their middle plates are this close
ROTATION_TOL = 1e-4  # rad: ... and their middle-plate rotations differ by at most this angle
SENSITIVITY = (0.1, 10.0)  # the tolerances are also tried at these multiples
STARTS = "starts.jsonl"
RESULTS = "results.md"
FIGURE = "fig4_local_optima.png"
SYMMETRY_TOL = 1e-3  # m and rad: an optimum's 120 deg image matches another optimum this closely
TABLE_SYMMETRY_TOL = 1e-5  # m: a joint table counts as 3-fold symmetric when this close
C3_ANGLE = 2.0 * np.pi / 3.0  # rad
#: Paper, Section 2.5: 22 distinct optima from 100 starts, max forces 457-519 N.
PAPER_OPTIMA = 22
PAPER_FORCE_RANGE = (457.0, 519.0)
VALID = (OptStatus.OPTIMAL.value, OptStatus.OVER_FORCE_MAX.value)
HEADLINE = "default"


@dataclasses.dataclass(frozen=True)
class Sampling:
    """Spread of the start draws: sigma_pos m per position component, sigma_rot rad per
    rotation-vector component."""

    label: str
    sigma_pos: float
    sigma_rot: float


SAMPLINGS = (
    Sampling("narrow", 0.05, 0.10),
    Sampling(HEADLINE, 0.10, 0.25),
    Sampling("wide", 0.20, 0.50),
)


@dataclasses.dataclass(frozen=True)
class StartRow:
    """One start. start_taa / middle_taa: (6,) TAA [m, rad] of the middle plate, base frame,
    before and after OPT. max_force: N, max |leg force| of the answer (None when the statics
    are singular there). optimum: the id of the local optimum reached, None when the answer is
    not one (see the module docstring)."""

    index: int
    status: str
    solver_status: str
    iterations: int
    solve_time: float  # s, wall clock of this start's OPT
    max_force: float | None
    start_taa: tuple[float, ...]
    middle_taa: tuple[float, ...]
    optimum: int | None


@dataclasses.dataclass(frozen=True)
class Optimum:
    """One distinct local optimum: id 0 is the lowest max force. max_force (N) and
    middle_taa ((6,) TAA [m, rad]) are those of its lowest-force member; starts: how many
    starts reached it."""

    id: int
    max_force: float
    starts: int
    middle_taa: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class LocalOptima:
    """One sampling's study: rows in start order, optima by id."""

    sampling: Sampling
    seed: int
    rows: tuple[StartRow, ...]
    optima: tuple[Optimum, ...]


# --- the study ------------------------------------------------------------------


def two_sp_config(config: AssemblerConfig) -> AssemblerConfig:
    """The configured chain cut to 2 SPs: ``num_sps`` alone cannot change, as plate_masses
    must have num_sps + 1 entries; keep the base, the first interior plate (two halves) and
    the end effector."""
    if config.num_sps < 2:
        raise ValueError(f"need a chain of at least 2 SPs, got {config.num_sps}")
    masses = config.plate_masses
    return config.replace(num_sps=2, plate_masses=[masses[0], masses[1], masses[-1]])


def start_poses(goal: np.ndarray, starts: int, seed: int, sampling: Sampling) -> np.ndarray:
    """(starts, 6) middle-plate TAA [m, rad]: normal about the straight stack's midpoint."""
    z = np.random.default_rng(seed).standard_normal((starts, 6))
    centre = np.concatenate([0.5 * goal[:3], np.zeros(3)])
    scale = np.repeat([sampling.sigma_pos, sampling.sigma_rot], 3)
    return centre + scale * z


def is_local_optimum(status: str, solver_status: str) -> bool:
    return status in VALID and solver_status in SUCCESS


def pair_distances(taas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position distances (K, K) m and rotation angles (K, K) rad between (K, 6) TAA poses.

    The angle comes from |R_a - R_b|_F = 2 sqrt(2) sin(angle / 2), exact near 0, where the
    arccos of a trace loses half the digits (1e-8 rad floor).
    """
    p = taas[:, :3]
    R = rotvec_to_matrix(taas[:, 3:])
    dp = np.linalg.norm(p[:, None] - p[None], axis=2)
    fro = np.linalg.norm(R[:, None] - R[None], axis=(2, 3))
    return dp, 2.0 * np.arcsin(np.minimum(1.0, fro / (2.0 * np.sqrt(2.0))))


def components(adjacent: np.ndarray) -> np.ndarray:
    """(K,) labels of the connected components of a symmetric (K, K) bool relation,
    numbered in order of first appearance."""
    labels = np.full(len(adjacent), -1)
    n = 0
    for seed in range(len(adjacent)):
        if labels[seed] >= 0:
            continue
        todo = [seed]
        labels[seed] = n
        while todo:
            for j in np.flatnonzero(adjacent[todo.pop()] & (labels < 0)):
                labels[j] = n
                todo.append(int(j))
        n += 1
    return labels


def optimum_ids(
    taas: np.ndarray, forces: np.ndarray, position_tol: float, rotation_tol: float
) -> np.ndarray:
    """(K,) optimum id of each of K converged answers ((K, 6) middle-plate TAA, (K,) max
    force N): single-linkage groups within both tolerances, numbered by their lowest force."""
    if len(taas) == 0:
        return np.zeros(0, dtype=int)
    dp, dr = pair_distances(taas)
    labels = components((dp <= position_tol) & (dr <= rotation_tol))
    best = [float(np.min(forces[labels == k])) for k in range(labels.max() + 1)]
    rank = np.argsort(best, kind="stable")
    return np.argsort(rank)[labels]


def run(
    config: AssemblerConfig,
    starts: int = 100,
    seed: int = 1,
    sigma_pos: float = 0.10,
    sigma_rot: float = 0.25,
    label: str = HEADLINE,
) -> LocalOptima:
    """OPT from ``starts`` random middle plates of the 2-SP Assembler (one core, in turn),
    answers grouped into distinct local optima at :data:`POSITION_TOL` / :data:`ROTATION_TOL`.

    Args:
        config: the package's Assembler config (any chain of >= 2 SPs; cut to 2 here).
        sigma_pos: m, sigma_rot: rad, per component of the start draws.
    """
    two = two_sp_config(config)
    sampling = Sampling(label, sigma_pos, sigma_rot)
    goal = np.array(GOAL)
    draws = start_poses(goal, starts, seed, sampling)
    results = []
    for k, mid in enumerate(draws):
        init = plates_from_taa(np.array([np.zeros(6), mid, goal]))
        results.append(optimise(two, goal, init, start=f"{label}{k}"))
    middles = np.array([plates_to_taa(r.report.T_base_plate[1:2])[0] for r in results])
    forces = np.array([r.max_force for r in results])
    ok = np.array([is_local_optimum(r.status.value, r.solver_status) for r in results], bool)
    ids = np.full(starts, -1)
    ids[ok] = optimum_ids(middles[ok], forces[ok], POSITION_TOL, ROTATION_TOL)
    rows = tuple(
        StartRow(
            index=k,
            status=r.status.value,
            solver_status=r.solver_status,
            iterations=r.iterations,
            solve_time=r.solve_time,
            max_force=float(forces[k]) if np.isfinite(forces[k]) else None,
            start_taa=tuple(draws[k].tolist()),
            middle_taa=tuple(middles[k].tolist()),
            optimum=int(ids[k]) if ok[k] else None,
        )
        for k, r in enumerate(results)
    )
    return LocalOptima(sampling, seed, rows, summarise_optima(rows))


def summarise_optima(rows: tuple[StartRow, ...]) -> tuple[Optimum, ...]:
    """Per-optimum summary of rows that carry optimum ids."""
    out = []
    for k in sorted({r.optimum for r in rows if r.optimum is not None}):
        members = [r for r in rows if r.optimum == k]
        best = min(members, key=lambda r: (r.max_force, r.index))
        assert best.max_force is not None, "an optimum is a valid pose: its forces exist"
        out.append(Optimum(k, best.max_force, len(members), best.middle_taa))
    return tuple(out)


# --- rows on disk -----------------------------------------------------------------


def header_row(
    config: AssemblerConfig, command: str, starts: int, seed: int, wall_time: float
) -> dict[str, Any]:
    """What results.md and the figure need besides the per-start rows."""
    two = two_sp_config(config)
    return {
        "kind": "header",
        "command": command,
        "goal": list(GOAL),
        "starts": starts,
        "seed": seed,
        "samplings": [dataclasses.asdict(s) for s in SAMPLINGS],
        "headline": HEADLINE,
        "position_tol": POSITION_TOL,
        "rotation_tol": ROTATION_TOL,
        "plate_masses": two.plate_masses.tolist(),
        "payload_mass": two.payload_mass,
        "payload_point": two.payload_point.tolist(),  # m, end-effector frame
        "gravity": two.gravity.tolist(),  # m/s^2, base frame
        "force_max": two.force_max,
        # per SP, (6, 3) m: bottom joints in its bottom plate's frame, top joints in its top's
        "joints_bottom": [sp.joints_bottom.tolist() for sp in two.sps],
        "joints_top": [sp.joints_top.tolist() for sp in two.sps],
        "machine": f"{platform.machine()}, Python {platform.python_version()}, one process",
        "wall_time": wall_time,
    }


def start_row(sampling: str, row: StartRow) -> dict[str, Any]:
    return {"kind": "start", "sampling": sampling, **dataclasses.asdict(row)}


def read_rows(path: Path) -> list[dict[str, Any]]:
    """starts.jsonl back as dicts, header first."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _split(rows: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, list[dict]]]:
    """(header, sampling label -> its start rows in order)."""
    header = rows[0]
    if header.get("kind") != "header":
        raise ValueError("starts.jsonl must begin with its header row")
    by: dict[str, list[dict]] = {s["label"]: [] for s in header["samplings"]}
    for r in rows[1:]:
        by[r["sampling"]].append(r)
    return header, by


def _start_row(r: dict[str, Any]) -> StartRow:
    """A start row read back from starts.jsonl (its lists as tuples)."""
    fields = {k: v for k, v in r.items() if k not in ("kind", "sampling")}
    fields["start_taa"], fields["middle_taa"] = tuple(r["start_taa"]), tuple(r["middle_taa"])
    return StartRow(**fields)


def _optimum_table(starts: list[dict]) -> list[Optimum]:
    return list(summarise_optima(tuple(_start_row(r) for r in starts)))


def _converged(starts: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(K, 6) middle-plate TAA and (K,) max force N of the rows that reached an optimum."""
    ok = [r for r in starts if r["optimum"] is not None]
    return (
        np.array([r["middle_taa"] for r in ok]).reshape(-1, 6),
        np.array([r["max_force"] for r in ok], dtype=float),
    )


def _count(taas: np.ndarray, forces: np.ndarray, scale: float, header: dict) -> int:
    ids = optimum_ids(taas, forces, header["position_tol"] * scale, header["rotation_tol"] * scale)
    return int(ids.max()) + 1 if len(ids) else 0


# --- symmetry ----------------------------------------------------------------------


def c3_symmetric(header: dict) -> bool:
    """The loads and every joint table map onto themselves (some leg order) under
    Rz(120 deg): gravity along z, the payload on the end effector's z axis."""
    g, payload = np.array(header["gravity"]), np.array(header["payload_point"])
    if (
        np.linalg.norm(g[:2]) > TABLE_SYMMETRY_TOL
        or np.linalg.norm(payload[:2]) > TABLE_SYMMETRY_TOL
    ):
        return False
    Rz = rot_z(C3_ANGLE)
    for table in header["joints_bottom"] + header["joints_top"]:
        a = np.array(table)
        gaps = np.linalg.norm((a @ Rz.T)[:, None] - a[None], axis=2).min(axis=1)
        if np.max(gaps) > TABLE_SYMMETRY_TOL:
            return False
    return True


def symmetry_classes(optima: list[Optimum]) -> np.ndarray:
    """(K,) class of each optimum: optima whose middle plates map onto each other under
    conjugation by Rz(+-120 deg) (position Rz p, rotation vector Rz r) share one, numbered by
    their lowest force (optima arrive sorted by force)."""
    taas = np.array([o.middle_taa for o in optima]).reshape(-1, 6)
    Rz = np.kron(np.eye(2), rot_z(C3_ANGLE))  # (6, 6): p and r rotated alike
    images = taas @ Rz.T
    both = np.concatenate([taas, images])
    dp, dr = pair_distances(both)
    k = len(taas)
    # an optimum's image close to another optimum links the two (the relation is symmetric:
    # a's image near b means b's -120 deg image near a)
    near = (dp[k:, :k] <= SYMMETRY_TOL) & (dr[k:, :k] <= SYMMETRY_TOL)
    return components(near | near.T | np.eye(k, dtype=bool))


# --- results.md -----------------------------------------------------------------------


def _range(forces: list[float]) -> str:
    return f"{min(forces):.1f} - {max(forces):.1f}" if forces else "-"


def _vec(v: list[float] | tuple[float, ...], digits: int) -> str:
    return "[" + ", ".join(f"{x:.{digits}f}" for x in v) + "]"


def _class_name(k: int) -> str:
    return chr(ord("A") + k) if k < 26 else f"C{k}"


def _spread(taas: np.ndarray, ids: np.ndarray) -> tuple[float, float, float, float]:
    """(max position, max angle inside one optimum; position, angle of the closest two
    distinct optima by max(dp / POSITION_TOL, dr / ROTATION_TOL)), m and rad."""
    if len(ids) == 0:
        return (float("nan"),) * 4
    dp, dr = pair_distances(taas)
    same = ids[:, None] == ids[None]
    inside = (float(dp[same].max()), float(dr[same].max()))
    if np.all(same):
        return (*inside, float("nan"), float("nan"))
    score = np.where(same, np.inf, np.maximum(dp / POSITION_TOL, dr / ROTATION_TOL))
    i, j = np.unravel_index(np.argmin(score), score.shape)
    return (*inside, float(dp[i, j]), float(dr[i, j]))


def summary_from_rows(rows: list[dict[str, Any]]) -> str:
    """results.md, from starts.jsonl's rows alone (header first)."""
    header, by = _split(rows)
    samplings = {s["label"]: s for s in header["samplings"]}
    head = by[header["headline"]]
    optima = _optimum_table(head)
    symmetric = c3_symmetric(header)
    classes = symmetry_classes(optima) if symmetric else np.arange(len(optima))
    n_classes = int(classes.max()) + 1 if len(optima) else 0
    s = samplings[header["headline"]]
    ptol, rtol = header["position_tol"], header["rotation_tol"]
    goal = header["goal"]
    lines = [
        "# Local optima of the 2-SP Assembler (paper Section 2.5, Figure 4)",
        "",
        f"Command: `{header['command']}`",
        "",
        f"Goal p = {_vec(goal[:3], 2)} m, r = {_vec(goal[3:], 0)} rad; 2 SPs, plate masses "
        f"{header['plate_masses']} kg, payload {header['payload_mass']:g} kg. OPT (reduced "
        "formulation, IPOPT) minimising the max |leg force| from "
        f"{header['starts']} random middle-plate starts per sampling (seed {header['seed']}: "
        "every sampling scales the same standard-normal draws), one process. Wall time "
        f"{header['wall_time']:.1f} s ({header['machine']}).",
        "",
        f"## Headline: sampling `{s['label']}` (sigma {s['sigma_pos']:g} m, "
        f"{s['sigma_rot']:g} rad)",
        "",
        "| | ours | paper |",
        "| --- | ---: | ---: |",
        f"| distinct local optima | {len(optima)} | {PAPER_OPTIMA} |",
        f"| max leg force of the optima (N) | {_range([o.max_force for o in optima])} | "
        f"{PAPER_FORCE_RANGE[0]:.0f} - {PAPER_FORCE_RANGE[1]:.0f} |",
        f"| classes up to the 3-fold symmetry about z | "
        f"{n_classes if symmetric else 'n/a (not symmetric)'} | - |",
        "",
        f"Statuses: {_statuses(head)}.",
        "",
    ]
    taas, forces = _converged(head)
    tight, loose = (_count(taas, forces, m, header) for m in SENSITIVITY)
    ids = np.array([r["optimum"] for r in head if r["optimum"] is not None], dtype=int)
    in_p, in_r, near_p, near_r = _spread(taas, ids)
    lines += [
        f"Tolerance: two converged answers are one optimum when their middle plates are within "
        f"{ptol:g} m and {rtol:g} rad (single linkage). Tolerance sensitivity: "
        f"{tight} distinct optima at {ptol * SENSITIVITY[0]:g} m / {rtol * SENSITIVITY[0]:g} "
        f"rad, {len(optima)} at {ptol:g} m / {rtol:g} rad, {loose} at "
        f"{ptol * SENSITIVITY[1]:g} m / {rtol * SENSITIVITY[1]:g} rad. The answers of one "
        f"optimum agree within {in_p:.1e} m / {in_r:.1e} rad; the closest two distinct optima "
        f"are {near_p:.3f} m / {near_r:.3f} rad apart.",
        "",
        "Symmetry: both SPs' joint tables map onto themselves under a 120 deg rotation about z, "
        "as do the base, the goal and gravity, so conjugating a stack by Rz(120 deg) gives a "
        "different pose with the same leg forces (legs relabelled). Optima related that way "
        f"share a class (matched within {SYMMETRY_TOL:g} m / rad: the tables are symmetric to "
        "their 6 printed decimals only, which is also why a class's forces differ in the "
        "third decimal).",
        "",
        f"## Optima of `{s['label']}`",
        "",
        "| id | class | max force (N) | starts | middle plate p (m) | middle plate r (rad) |",
        "| ---: | :---: | ---: | ---: | --- | --- |",
    ]
    for o, c in zip(optima, classes):
        lines.append(
            f"| {o.id} | {_class_name(int(c))} | {o.max_force:.3f} | {o.starts} | "
            f"{_vec(o.middle_taa[:3], 4)} | {_vec(o.middle_taa[3:], 4)} |"
        )
    lines += [
        "",
        "## Samplings (the paper's sigma is unstated)",
        "",
        "| sampling | sigma p (m) | sigma r (rad) | statuses | distinct optima "
        f"(x{SENSITIVITY[0]:g}, x1, x{SENSITIVITY[1]:g} tolerance) | classes | "
        "force range (N) | solve time (s) |",
        "| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |",
    ]
    for label, starts in by.items():
        sp = samplings[label]
        taas, forces = _converged(starts)
        counts = [_count(taas, forces, m, header) for m in (SENSITIVITY[0], 1.0, SENSITIVITY[1])]
        opt = _optimum_table(starts)
        n_cls = int(symmetry_classes(opt).max()) + 1 if opt and symmetric else "-"
        lines.append(
            f"| {label} | {sp['sigma_pos']:g} | {sp['sigma_rot']:g} | {_statuses(starts)} | "
            f"{', '.join(map(str, counts))} | {n_cls} | {_range([o.max_force for o in opt])} | "
            f"{sum(r['solve_time'] for r in starts):.1f} |"
        )
    every = [r for starts in by.values() for r in starts]
    taas, forces = _converged(every)
    lines += [
        "",
        f"All samplings together ({len(every)} starts): {_count(taas, forces, 1.0, header)} "
        "distinct optima.",
        "",
        "Paper: 22 optima, 457 - 519 N, from 100 starts of unstated sigma, on the paper's "
        "QCQP; our statics follow NOTES.md, not eqs. (14)-(18) literally, so absolute forces "
        "need not match.",
        "",
    ]
    return "\n".join(lines)


def _statuses(starts: list[dict]) -> str:
    """'optimal 97, infeasible 3; 97 converged optima' in OptStatus order."""
    counts = [
        f"{st.value} {n}"
        for st in OptStatus
        if (n := sum(r["status"] == st.value for r in starts))
    ]
    converged = sum(r["optimum"] is not None for r in starts)
    return f"{', '.join(counts)}; {converged} converged optima"


# --- the figure -----------------------------------------------------------------------


def _starts(n: int) -> str:
    return f"{n} start" if n == 1 else f"{n} starts"


def _stack_points(
    header: dict, middle_taa: list[float]
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """A 2-SP stack for drawing, m, base frame: plate centres (3, 3); legs (12, 2, 3), SP 0's
    first, each bottom then top joint; per plate a closed outline (K + 1, 3) through the
    joints it carries, in angular order about its centre."""
    plates = plates_from_taa(np.array([np.zeros(6), middle_taa, header["goal"]]))
    bottom = [np.array(t) for t in header["joints_bottom"]]  # (6, 3) each, plate frames
    top = [np.array(t) for t in header["joints_top"]]
    legs = np.array(
        [
            np.stack([apply(plates[i], bottom[i]), apply(plates[i + 1], top[i])], axis=1)
            for i in range(2)
        ]
    ).reshape(12, 2, 3)
    outlines = []
    for T, local in zip(plates, (bottom[0], np.concatenate([top[0], bottom[1]]), top[1])):
        ring = local[np.argsort(np.arctan2(local[:, 1], local[:, 0]))]
        outlines.append(apply(T, np.concatenate([ring, ring[:1]])))
    return plates[:, :3, 3], legs, outlines


def _view_azimuth(middles: list[np.ndarray]) -> float:
    """deg: look from between the drawn middle plates, so both bends show side by side (a lone
    stack is seen side-on to its bend)."""
    angles = [np.arctan2(m[1], m[0]) for m in middles]
    if len(angles) == 1:
        return float(np.degrees(angles[0]) - 90.0)
    return float(np.degrees(np.arctan2(np.sum(np.sin(angles)), np.sum(np.cos(angles)))))


def figure_from_rows(rows: list[dict[str, Any]], path: Path) -> Path:
    """Figure 4 from starts.jsonl's rows: (A) the headline sampling's distinct optima by max
    force, with how many starts reached each; (B) the best and the worst optimum's stack."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # untyped package; importing it registers the "3d" projection
    from mpl_toolkits.mplot3d import Axes3D

    header, by = _split(rows)
    optima = _optimum_table(by[header["headline"]])
    symmetric = c3_symmetric(header)
    classes = symmetry_classes(optima) if symmetric else np.arange(len(optima))
    fig = plt.figure(figsize=(14, 6.2))
    grid = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.1))
    ax = fig.add_subplot(grid[0])
    ax.axhspan(
        *PAPER_FORCE_RANGE,
        color="tab:grey",
        alpha=0.2,
        label=f"paper: {PAPER_OPTIMA} optima, {PAPER_FORCE_RANGE[0]:.0f}-"
        f"{PAPER_FORCE_RANGE[1]:.0f} N",
    )
    colours = plt.get_cmap("tab10")
    for c in range(int(classes.max()) + 1 if len(optima) else 0):
        mine = [o for o, k in zip(optima, classes) if k == c]
        name = f"class {_class_name(c)}" if symmetric else f"optimum {mine[0].id}"
        ax.scatter(
            [o.id for o in mine],
            [o.max_force for o in mine],
            s=[30 + 4 * o.starts for o in mine],  # area grows with the starts that found it
            color=colours(c % 10),
            edgecolor="k",
            zorder=3,
            label=f"{name}: {mine[0].max_force:.1f} N, {_starts(sum(o.starts for o in mine))}",
        )
        for o in mine:
            ax.annotate(
                f"{o.starts}",
                (o.id, o.max_force),
                textcoords="offset points",
                xytext=(0, 9),
                ha="center",
                fontsize=9,
            )
    s = next(x for x in header["samplings"] if x["label"] == header["headline"])
    ax.set(
        xlabel="local optimum (id, by max force)",
        ylabel="max |leg force| (N)",
        title=f"A: {len(optima)} distinct optima from {len(by[header['headline']])} starts "
        f"(sigma {s['sigma_pos']:g} m, {s['sigma_rot']:g} rad); number: starts reaching it",
    )
    ax.set_xticks([o.id for o in optima])
    forces = [o.max_force for o in optima] + list(PAPER_FORCE_RANGE)
    ax.set_ylim(min(forces) - 15, max(forces) + 25)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.title.set_fontsize(10)

    ax3 = fig.add_subplot(grid[1], projection="3d")
    assert isinstance(ax3, Axes3D)
    drawn = []
    if optima:
        # each stack in its class's panel-A colour; black when both share the class
        worst = colours(int(classes[-1]) % 10) if classes[-1] != classes[0] else "k"
        ends = [(optima[0], colours(int(classes[0]) % 10), "best"), (optima[-1], worst, "worst")]
        for o, colour, which in ends[: 1 if len(optima) == 1 else 2]:
            centres, legs, outlines = _stack_points(header, list(o.middle_taa))
            drawn.append(centres[1])
            for k, leg in enumerate(legs):
                name = f"{which}: optimum {o.id}, {o.max_force:.1f} N (12 legs)"
                ax3.plot(*leg.T, color=colour, lw=1.6, label=name if k == 0 else None)
            for ring in outlines:
                ax3.plot(*ring.T, color=colour, lw=0.8, alpha=0.6)
            ax3.plot(*centres.T, "o:", color=colour, ms=5, lw=0.8)
        ax3.plot([], [], "o:", color="k", ms=5, lw=0.8, label="plate centres")
        ax3.plot([], [], color="k", lw=0.8, alpha=0.6, label="plates (through their joints)")
    lim = 0.45  # m: the middle plates sit ~0.3 m off axis, the goal 0.65 m up
    ticks = np.arange(-0.4, 0.41, 0.2)
    ax3.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(0.0, 2 * lim))
    ax3.set_xticks(ticks)
    ax3.set_yticks(ticks)
    ax3.set_zticks(ticks + 0.4)
    ax3.set_box_aspect((1.0, 1.0, 1.0))  # equal ranges: true shapes
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.view_init(elev=15, azim=_view_azimuth(drawn) if drawn else -60.0)
    ax3.set_title("B: best and worst optimum (base, middle plate, goal)", fontsize=10)
    ax3.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- entry point -------------------------------------------------------------------------


def main(config: AssemblerConfig, out_dir: Path, command: str, starts: int, seed: int) -> int:
    """Every sampling of :data:`SAMPLINGS`, then starts.jsonl, results.md and the figure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    studies = []
    for s in SAMPLINGS:
        print(f"[bench] optima: {s.label}, {starts} starts", file=sys.stderr)
        studies.append(run(config, starts, seed, s.sigma_pos, s.sigma_rot, s.label))
    rows = [header_row(config, command, starts, seed, time.perf_counter() - t0)]
    rows += [start_row(st.sampling.label, r) for st in studies for r in st.rows]
    (out_dir / STARTS).write_text("".join(json.dumps(r) + "\n" for r in rows))
    raw.write_meta(out_dir, {"bench": "optima"})  # the run's facts are the header row
    text, figures = report(out_dir, out_dir)  # from the file, as a later rebuild sees it
    (out_dir / RESULTS).write_text(text)
    print(text)
    print(f"[bench] wrote {figures[0]}", file=sys.stderr)
    return 0


def report(out_dir: Path, figures_dir: Path) -> tuple[str, list[Path]]:
    """results.md's text, rebuilt from ``out_dir``'s starts.jsonl; the figure, drawn into
    ``figures_dir``."""
    rows = read_rows(out_dir / STARTS)
    figures_dir.mkdir(parents=True, exist_ok=True)
    return summary_from_rows(rows), [figure_from_rows(rows, figures_dir / FIGURE)]
