"""Per-SP inverse kinematics and the kinematic validity constraints (Section 2.4).

All per-SP quantities are in the SP's own frame (its bottom plate). A pose
``T_bottom_top`` is the (4, 4) pose of the top plate in that frame. Margins are
signed: >= 0 satisfied, < 0 violated by that much (in the constraint's own unit).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from assembler_ros.core.chain import decompose
from assembler_ros.core.config import AssemblerConfig, SPGeometry
from assembler_ros.core.transforms import matrix_to_rotvec

VALIDITY_TOL = 1e-6  # NOTES.md: constraints hold within 1e-6 (m, rad or cosine)

#: Per-leg constraints, in the order they are reported.
LEG_CONSTRAINTS = ("leg_length_min", "leg_length_max", "bottom_angle", "top_angle", "leg_up")
#: Per-SP plate rotation constraints R[k, k] >= cos(theta_R_max) (eq. 12).
ROTATION_CONSTRAINTS = ("plate_rotation_x", "plate_rotation_y", "plate_rotation_z")


def leg_up_implied(sp: SPGeometry) -> bool:
    """True when the bottom-angle constraint already keeps every leg pointing up.

    A leg within angle_max of its rest direction, itself alpha from vertical, is at most
    angle_max + alpha from vertical; below 90 deg its z component is positive, so the
    optimiser need not carry eq. 11 (the numpy check still does).
    """
    rest = sp.rest_legs
    alpha = np.arccos(rest[:, 2] / np.linalg.norm(rest, axis=1))
    return bool(np.all(sp.angle_max + alpha < np.pi / 2))


def leg_vectors(sp: SPGeometry, T_bottom_top: np.ndarray) -> np.ndarray:
    """Leg vectors L_j = T <> p_LT_j - p_LB_j (eqs. 6-7).

    Returns:
        (6, 3) m, bottom-plate frame, bottom joint to top joint.
    """
    R, p = T_bottom_top[:3, :3], T_bottom_top[:3, 3]
    return sp.joints_top @ R.T + p - sp.joints_bottom


def leg_lengths(sp: SPGeometry, T_bottom_top: np.ndarray) -> np.ndarray:
    """Inverse kinematics (eq. 7): (6,) leg lengths in m."""
    return np.linalg.norm(leg_vectors(sp, T_bottom_top), axis=1)


def chain_leg_lengths(config: AssemblerConfig, T_base_plate: np.ndarray) -> np.ndarray:
    """(N, 6) m, leg lengths of every SP of a stack of plate poses (N + 1, 4, 4)."""
    rel = decompose(T_base_plate)
    return np.array([leg_lengths(config.sp(i), T) for i, T in enumerate(rel)])


def sp_margins(sp: SPGeometry, T_bottom_top: np.ndarray) -> dict[str, np.ndarray]:
    """Every SP-frame validity constraint with its margin.

    - leg_length_min / max (eq. 8): |L| - L_min, L_max - |L|, m.
    - bottom_angle (eq. 9): L_hat . L_rest_hat - cos(theta_max).
    - top_angle (eq. 10): L_hat . (R L_rest_hat) - cos(theta_max).
    - leg_up (eq. 11, per leg): L_z, m.
    - plate_rotation_k (eq. 12): R[k, k] - cos(theta_R_max).

    Returns:
        name -> (6,) per leg, or (1,) for each rotation constraint.
    """
    L = leg_vectors(sp, T_bottom_top)
    length = np.linalg.norm(L, axis=1)
    L_hat = L / length[:, None]
    rest = sp.rest_legs
    rest_hat = rest / np.linalg.norm(rest, axis=1)[:, None]
    R = T_bottom_top[:3, :3]
    cos_max = np.cos(sp.angle_max)
    cos_rot = np.cos(sp.rotation_max)
    out = {
        "leg_length_min": length - sp.length_min,
        "leg_length_max": sp.length_max - length,
        "bottom_angle": np.einsum("ij,ij->i", L_hat, rest_hat) - cos_max,
        "top_angle": np.einsum("ij,ij->i", L_hat, rest_hat @ R.T) - cos_max,
        "leg_up": L[:, 2],
    }
    for k, name in enumerate(ROTATION_CONSTRAINTS):
        out[name] = np.array([R[k, k] - cos_rot])
    return out


@dataclasses.dataclass(frozen=True)
class Violation:
    """One violated constraint: SP and leg index (0-based, None when not per SP/leg)."""

    sp: int | None
    leg: int | None
    constraint: str
    margin: float


def end_effector_error(T_base_ee: np.ndarray, T_base_goal: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error rad) between the end effector and a goal."""
    dp = float(np.linalg.norm(T_base_ee[:3, 3] - T_base_goal[:3, 3]))
    dr = float(np.linalg.norm(matrix_to_rotvec(T_base_goal[:3, :3].T @ T_base_ee[:3, :3])))
    return dp, dr


def kinematic_violations(
    config: AssemblerConfig,
    T_base_plate: np.ndarray,
    T_base_goal: np.ndarray | None = None,
    tol: float = VALIDITY_TOL,
) -> list[Violation]:
    """Every violated kinematic constraint of a stack, base first, then SP by SP.

    Checks plate 0 is the base (identity, M6), every SP's constraints in its own frame,
    and, when a goal is given, that plate N is at the goal (M13).

    Args:
        T_base_plate: (N + 1, 4, 4) plate poses in the base frame.
        T_base_goal: (4, 4) goal pose of the end effector, base frame, or None.
    """
    if T_base_plate.shape != (config.num_sps + 1, 4, 4):
        raise ValueError(
            f"expected {config.num_sps + 1} plate poses for {config.num_sps} SPs, "
            f"got {T_base_plate.shape[0]}"
        )
    out: list[Violation] = []
    base_p, base_r = end_effector_error(T_base_plate[0], np.eye(4))
    for name, err in (("base_position", base_p), ("base_rotation", base_r)):
        if err > tol:
            out.append(Violation(None, None, name, -err))
    for i, T in enumerate(decompose(T_base_plate)):
        for name, margins in sp_margins(config.sp(i), T).items():
            if margins.min() >= -tol:  # the common case, without the index search
                continue
            per_leg = name in LEG_CONSTRAINTS
            for j in np.flatnonzero(margins < -tol):
                out.append(Violation(i, int(j) if per_leg else None, name, float(margins[j])))
    if T_base_goal is not None:
        dp, dr = end_effector_error(T_base_plate[-1], T_base_goal)
        for name, err in (("end_effector_position", dp), ("end_effector_rotation", dr)):
            if err > tol:
                out.append(Violation(None, None, name, -err))
    return out
