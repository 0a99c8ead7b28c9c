"""Single-SP forward kinematics: the top-plate pose from six leg lengths.

Newton-Raphson warm-started from a given pose (the previous solution when tracking a
moving robot), with a damped least-squares fallback (scipy's Levenberg-Marquardt)
from the same start. The result always carries a status: a failure is reported, never
replaced by the rest ("home") pose.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np
from scipy.optimize import least_squares

from assembler_ros.core.config import SPGeometry
from assembler_ros.core.kinematics import leg_lengths, leg_vectors
from assembler_ros.core.transforms import cross, make_transform, matrix_to_rotvec, rotvec_to_matrix

FK_TOL = 1e-12  # m, largest leg-length residual accepted as converged
MAX_NEWTON_STEPS = 30
MAX_STEP_POSITION = 0.05  # m per Newton step: keeps a poor start from jumping branches
MAX_STEP_ROTATION = 0.2  # rad per Newton step


class FKStatus(str, enum.Enum):
    CONVERGED = "converged"  # Newton-Raphson from the warm start
    CONVERGED_FALLBACK = "converged_fallback"  # Newton failed; least squares succeeded
    FAILED = "failed"  # no pose reproduces the lengths from this start


@dataclasses.dataclass(frozen=True)
class FKResult:
    """T_bottom_top: (4, 4) best pose found; residual: m, max |length error| there."""

    T_bottom_top: np.ndarray
    status: FKStatus
    iterations: int
    residual: float

    @property
    def ok(self) -> bool:
        return self.status is not FKStatus.FAILED


def length_jacobian(sp: SPGeometry, T_bottom_top: np.ndarray) -> np.ndarray:
    """d(leg lengths)/d(v, omega) for the perturbation T -> [exp([omega]) R, p + v].

    Row j is [u_j, (R a_j) x u_j] with u_j the unit leg vector and a_j the top joint
    in the top-plate frame: dl_j = u_j . (v + omega x R a_j).

    Returns:
        (6, 6): columns v (m) then omega (rad), bottom-plate frame.
    """
    L = leg_vectors(sp, T_bottom_top)
    u = L / np.linalg.norm(L, axis=1, keepdims=True)
    arm = sp.joints_top @ T_bottom_top[:3, :3].T
    return np.concatenate([u, cross(arm, u)], axis=1)


def _newton(sp: SPGeometry, target: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, int, float]:
    R, p = T[:3, :3].copy(), T[:3, 3].copy()
    residual = np.inf
    for k in range(MAX_NEWTON_STEPS + 1):
        T = make_transform(R, p)
        err = target - leg_lengths(sp, T)
        residual = float(np.max(np.abs(err)))
        if residual < FK_TOL or k == MAX_NEWTON_STEPS:
            return T, k, residual
        try:
            step = np.linalg.solve(length_jacobian(sp, T), err)
        except np.linalg.LinAlgError:
            return T, k, residual
        v, w = step[:3], step[3:]
        scale = min(1.0, MAX_STEP_POSITION / max(np.linalg.norm(v), 1e-300),
                    MAX_STEP_ROTATION / max(np.linalg.norm(w), 1e-300))
        R = rotvec_to_matrix(scale * w) @ R
        p = p + scale * v
    raise AssertionError("unreachable")


def forward_kinematics(
    sp: SPGeometry, lengths: np.ndarray, T_start: np.ndarray | None = None
) -> FKResult:
    """Top-plate pose whose leg lengths equal ``lengths``.

    Args:
        sp: the SP's geometry.
        lengths: (6,) m, target leg lengths.
        T_start: (4, 4) warm start, bottom-plate frame; the SP's rest pose if None.
    Returns:
        FKResult; check ``.ok`` (or ``.status``) before using the pose.
    """
    lengths = np.asarray(lengths, dtype=float)
    if lengths.shape != (6,) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
        raise ValueError(f"FK needs 6 finite positive leg lengths, got {lengths}")
    start = sp.T_bottom_top_rest if T_start is None else np.asarray(T_start, dtype=float)
    T, its, residual = _newton(sp, lengths, start)
    if residual < FK_TOL:
        return FKResult(T, FKStatus.CONVERGED, its, residual)

    def fun(x: np.ndarray) -> np.ndarray:
        return leg_lengths(sp, make_transform(rotvec_to_matrix(x[3:]), x[:3])) - lengths

    x0 = np.concatenate([start[:3, 3], matrix_to_rotvec(start[:3, :3])])
    sol = least_squares(fun, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=300)
    T_ls = make_transform(rotvec_to_matrix(sol.x[3:]), sol.x[:3])
    T2, its2, residual2 = _newton(sp, lengths, T_ls)  # polish to FK_TOL
    total = its + int(sol.nfev) + its2
    if residual2 < FK_TOL:
        return FKResult(T2, FKStatus.CONVERGED_FALLBACK, total, residual2)
    best = (T2, residual2) if residual2 <= residual else (T, residual)
    return FKResult(best[0], FKStatus.FAILED, total, best[1])
