"""Spline-based IK heuristic, SIK (Section 3.3.1, with NOTES.md).

Plate centres lie on the interpolating cubic through the base, base * (0, 0, +2h/3),
goal * (0, 0, -2h/3) and the goal (h: an SP's rest height), parameterised by chord
length so a straight column of plates comes out evenly spaced; plate i sits at
parameter i / N. Plate rotations come from recursive averaging of the middle plate(s)
between two plates whose rotations are known. Recourse: an SP with a leg outside
[L_min, L_max] has its translation rescaled (rotation kept) until every leg is within
bounds and the plates above it are planned again from its new top plate; a rescaled
top SP moves the end effector off the goal, which the validity check then reports.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from assembler_ros.core.config import AssemblerConfig, SPGeometry
from assembler_ros.core.kinematics import leg_lengths
from assembler_ros.core.transforms import (
    apply,
    inverse,
    make_transform,
    matrix_to_rotvec,
    rotvec_to_matrix,
    taa_to_transform,
)

COINCIDENT_TOL = 1e-9  # m: spline points this close share a parameter; use uniform ones
NO_TRANSLATION_TOL = 1e-18  # m^2 of |p|^2: no translation for the length scale s to act on


@dataclasses.dataclass(frozen=True)
class SIKResult:
    """T_base_plate: (N + 1, 4, 4). rescaled: SPs whose legs the recourse rescaled;
    unfixable: SPs whose legs no translation scale could bring into bounds."""

    T_base_plate: np.ndarray
    rescaled: tuple[int, ...]
    unfixable: tuple[int, ...]


def spline_centres(n: int, height: float, T_base_goal: np.ndarray) -> np.ndarray:
    """(n + 1, 3) m: plate centres p(i / n) on the spline through base, helpers, goal (eq. 20)."""
    helper = np.array([0.0, 0.0, 2.0 * height / 3.0])
    pts = np.array([np.zeros(3), helper, apply(T_base_goal, -helper), T_base_goal[:3, 3]])
    chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if np.any(chord < COINCIDENT_TOL):  # coincident points: fall back to uniform parameters
        chord = np.ones(3)
    t = np.concatenate([[0.0], np.cumsum(chord)]) / chord.sum()
    # imported here: scipy.interpolate is ~0.5 s of start-up that only SIK's spline needs
    from scipy.interpolate import make_interp_spline

    centres = make_interp_spline(t, pts, k=3)(np.arange(n + 1) / n)
    centres[0], centres[-1] = pts[0], pts[-1]
    return centres


def average_rotation(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Halfway rotation between R_a and R_b, taken in TAA form in frame a."""
    return R_a @ rotvec_to_matrix(0.5 * matrix_to_rotvec(R_a.T @ R_b))


def recursive_rotations(n: int, R_goal: np.ndarray) -> np.ndarray:
    """(n + 1, 3, 3): plate 0 identity, plate n at the goal, the middle plate(s) averaged
    recursively (two middle plates, for an even count, both take the average)."""
    R = np.empty((n + 1, 3, 3))
    R[0], R[n] = np.eye(3), R_goal

    def fill(a: int, b: int) -> None:
        if b - a < 2:
            return
        lo, hi = (a + b) // 2, (a + b + 1) // 2
        R[lo] = R[hi] = average_rotation(R[a], R[b])
        fill(a, lo)
        fill(hi, b)

    fill(0, n)
    return R


def translation_scale_interval(
    sp: SPGeometry, T_bottom_top: np.ndarray
) -> tuple[float, float] | None:
    """Scales s keeping |R a_j + s p - b_j| in [L_min, L_max] for every leg, as the
    interval around the feasible s nearest 1, or None when no s works.

    Each bound is a quadratic in s: |c_j + s p|^2 = |p|^2 s^2 + 2 (c_j . p) s + |c_j|^2.
    """
    R, p = T_bottom_top[:3, :3], T_bottom_top[:3, 3]
    c = sp.joints_top @ R.T - sp.joints_bottom
    a, b, cc = p @ p, 2 * c @ p, np.einsum("ij,ij->i", c, c)
    if a < NO_TRANSLATION_TOL:  # no translation to scale: the lengths do not depend on s
        ok = np.all(cc >= sp.length_min**2) and np.all(cc <= sp.length_max**2)
        return (0.0, np.inf) if ok else None
    lo, hi = 0.0, np.inf  # the translation keeps its direction: s >= 0
    forbidden: list[tuple[float, float]] = []
    for bj, cj in zip(b, cc):
        # upper bound: a s^2 + b s + c - Lmax^2 <= 0 -> s in [r1, r2]
        disc = bj * bj - 4 * a * (cj - sp.length_max**2)
        if disc < 0:
            return None
        r1, r2 = (-bj - np.sqrt(disc)) / (2 * a), (-bj + np.sqrt(disc)) / (2 * a)
        lo, hi = max(lo, r1), min(hi, r2)
        # lower bound: a s^2 + b s + c - Lmin^2 >= 0 -> s outside (q1, q2)
        disc = bj * bj - 4 * a * (cj - sp.length_min**2)
        if disc > 0:
            forbidden.append(((-bj - np.sqrt(disc)) / (2 * a), (-bj + np.sqrt(disc)) / (2 * a)))
    if lo > hi:
        return None
    # Feasible set: [lo, hi] minus the union of the open forbidden intervals.
    pieces = [(lo, hi)]
    for f1, f2 in forbidden:
        pieces = [
            q for (x, y) in pieces for q in ((x, min(y, f1)), (max(x, f2), y)) if q[0] <= q[1]
        ]
    if not pieces:
        return None
    return min(
        pieces, key=lambda q: 0.0 if q[0] <= 1.0 <= q[1] else min(abs(q[0] - 1), abs(q[1] - 1))
    )


def rescale_into_bounds(sp: SPGeometry, T_bottom_top: np.ndarray) -> np.ndarray | None:
    """The SP pose with its translation scaled by the feasible s nearest 1, or None."""
    interval = translation_scale_interval(sp, T_bottom_top)
    if interval is None:
        return None
    s = float(np.clip(1.0, *interval))
    return make_transform(T_bottom_top[:3, :3], s * T_bottom_top[:3, 3])


def sik_chain(
    config: AssemblerConfig, num_sps: int, T_base_start: np.ndarray, T_base_goal: np.ndarray
) -> np.ndarray:
    """(num_sps + 1, 4, 4): the spline stack from a start plate to the goal, base frame.

    The spline and the rotation averaging are computed in the start plate's frame, so the
    same construction serves the whole chain and the part above a rescaled SP.
    """
    T_start_goal = inverse(T_base_start) @ T_base_goal
    centres = spline_centres(num_sps, float(config.rest_pose[2]), T_start_goal)
    rotations = recursive_rotations(num_sps, T_start_goal[:3, :3])
    return np.array([T_base_start @ make_transform(R, p) for R, p in zip(rotations, centres)])


def sik_init(config: AssemblerConfig, goal_taa: np.ndarray) -> SIKResult:
    """SIK initial stack for a goal end-effector pose (6,) TAA [m, rad], base frame.

    Recourse, SP by SP from the base: an SP with a leg out of [L_min, L_max] has its
    translation rescaled into bounds (rotation kept) and the plates above it are planned
    again by the spline from its new top plate to the goal ("the end effector position is
    recalculated accordingly"). Only a rescaled top SP moves the end effector off the goal.
    """
    n = config.num_sps
    T_goal = taa_to_transform(goal_taa)
    plates = sik_chain(config, n, np.eye(4), T_goal)
    rescaled, unfixable = [], []
    for i in range(n):
        sp = config.sp(i)
        rel = inverse(plates[i]) @ plates[i + 1]
        lengths = leg_lengths(sp, rel)
        if np.all(lengths >= sp.length_min) and np.all(lengths <= sp.length_max):
            continue
        fixed = rescale_into_bounds(sp, rel)
        if fixed is None:
            unfixable.append(i)
            continue
        rescaled.append(i)
        plates[i + 1] = plates[i] @ fixed
        if i + 1 < n:
            plates[i + 1 :] = sik_chain(config, n - i - 1, plates[i + 1], T_goal)
    return SIKResult(plates, tuple(rescaled), tuple(unfixable))
