"""Forward kinematics: each SP's top-plate pose from its six leg lengths.

Newton-Raphson (batched over the SPs of a chain) warm-started from a given pose (the
previous solution when tracking a moving robot), with a damped least-squares fallback
(scipy's Levenberg-Marquardt) from the same start. The result always carries a status: a
failure is reported, never replaced by the rest ("home") pose.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence

import numpy as np

from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import SPGeometry
from assembler_ros.core.kinematics import leg_lengths, leg_vectors
from assembler_ros.core.transforms import cross, make_transform, matrix_to_rotvec, rotvec_to_matrix

FK_TOL = 1e-12  # m, largest leg-length residual accepted as converged
MAX_NEWTON_STEPS = 30
MAX_STEP_POSITION = 0.05  # m per Newton step: keeps a poor start from jumping branches
MAX_STEP_ROTATION = 0.2  # rad per Newton step
LM_TOL = 1e-15  # x, f and gradient tolerance of the fallback: Newton polishes to FK_TOL after
LM_MAX_EVALUATIONS = 300  # residual evaluations of the fallback before it stops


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
    T = np.asarray(T_bottom_top, dtype=float)
    legs = leg_vectors(sp, T)
    return _length_jacobians(sp.joints_top @ T[:3, :3].T, legs, np.linalg.norm(legs, axis=1))


def _length_jacobians(arms: np.ndarray, legs: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(..., 6, 6) :func:`length_jacobian` from the top joints rotated into the bottom frame
    R a_j (..., 6, 3), the leg vectors (..., 6, 3) and their lengths (..., 6)."""
    u = legs / lengths[..., None]
    return np.concatenate([u, cross(arms, u)], axis=-1)


def _newton(
    sps: Sequence[SPGeometry], target: np.ndarray, T: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton-Raphson on K SPs at once, each stopped where it converges (or its Jacobian
    is singular), so each ends exactly as it would alone.

    Args:
        target: (K, 6) m leg lengths; T: (K, 4, 4) starts, bottom-plate frames.
    Returns:
        (K, 4, 4) poses, (K,) steps taken, (K,) m residuals max |length error|.
    """
    joints_bottom = np.array([sp.joints_bottom for sp in sps])
    joints_top = np.array([sp.joints_top for sp in sps])
    R, p = T[:, :3, :3].copy(), T[:, :3, 3].copy()
    steps = np.zeros(len(sps), dtype=int)
    done = np.zeros(len(sps), dtype=bool)
    for k in range(MAX_NEWTON_STEPS + 1):
        arms = joints_top @ R.transpose(0, 2, 1)
        legs = (
            arms + p[:, None, :] - joints_bottom
        )  # as kinematics.leg_lengths: the same residual to the bit
        lengths = np.linalg.norm(legs, axis=2)
        err = target - lengths
        residual = np.abs(err).max(axis=1)
        steps[~done] = k
        done |= residual < FK_TOL
        if done.all() or k == MAX_NEWTON_STEPS:
            break
        a = np.flatnonzero(~done)
        J = _length_jacobians(arms[a], legs[a], lengths[a])
        try:
            step = np.linalg.solve(J, err[a][..., None])[..., 0]
        except (
            np.linalg.LinAlgError
        ):  # find which: each of those stops where it is, as it would alone
            step, solved = np.zeros((len(a), 6)), np.ones(len(a), dtype=bool)
            for j in range(len(a)):
                try:
                    step[j] = np.linalg.solve(J[j], err[a[j]])
                except np.linalg.LinAlgError:
                    solved[j] = False
            done[a[~solved]] = True
            a, step = a[solved], step[solved]
        v, w = step[:, :3], step[:, 3:]
        v_norm, w_norm = (np.sqrt(np.einsum("ki,ki->k", x, x)) for x in (v, w))
        scale = np.minimum(
            1.0,
            np.minimum(
                MAX_STEP_POSITION / np.maximum(v_norm, 1e-300),
                MAX_STEP_ROTATION / np.maximum(w_norm, 1e-300),
            ),
        )
        R[a] = rotvec_to_matrix(scale[:, None] * w) @ R[a]
        p[a] += scale[:, None] * v
    out = np.zeros((len(sps), 4, 4))
    out[:, :3, :3], out[:, :3, 3], out[:, 3, 3] = R, p, 1.0
    return out, steps, residual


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
    if lengths.shape != (6,):
        raise ValueError(f"FK needs 6 finite positive leg lengths, got {lengths}")
    return chain_forward_kinematics(
        [sp], lengths[None], None if T_start is None else np.asarray(T_start)[None]
    )[0]


def chain_forward_kinematics(
    sps: Sequence[SPGeometry], lengths: np.ndarray, T_start: np.ndarray | None = None
) -> tuple[FKResult, ...]:
    """:func:`forward_kinematics` of K SPs, their Newton steps batched (the state node's
    and the simulator's per-message work).

    Args:
        sps: K SP geometries (``config.sps`` for a whole chain).
        lengths: (K, 6) m, target leg lengths.
        T_start: (K, 4, 4) warm starts, each in its SP's bottom-plate frame; rest poses if None.
    Returns:
        K FKResults, one per SP; check each ``.ok``.
    """
    lengths = np.asarray(lengths, dtype=float)
    if finite_array(lengths, (len(sps), 6)) is None or np.any(lengths <= 0):
        raise ValueError(
            f"FK needs 6 finite positive leg lengths per SP ({len(sps)} SPs), got {lengths}"
        )
    start = (
        np.array([sp.T_bottom_top_rest for sp in sps])
        if T_start is None
        else np.asarray(T_start, dtype=float)
    )
    if start.shape != (len(sps), 4, 4):
        raise ValueError(
            f"FK needs one (4, 4) warm start per SP ({len(sps)} SPs), got shape {start.shape}"
        )
    T, its, residual = _newton(sps, lengths, start)
    return tuple(
        FKResult(T[i], FKStatus.CONVERGED, int(its[i]), float(residual[i]))
        if residual[i] < FK_TOL
        else _least_squares(sps[i], lengths[i], start[i], (T[i], int(its[i]), float(residual[i])))
        for i in range(len(sps))
    )


def _least_squares(
    sp: SPGeometry, lengths: np.ndarray, start: np.ndarray, newton: tuple[np.ndarray, int, float]
) -> FKResult:
    """The fallback where Newton from ``start`` did not converge: damped least squares
    (Levenberg-Marquardt) from the same start, polished by Newton to FK_TOL."""
    # imported here: scipy.optimize is half a second of start-up that only a fallback needs
    from scipy.optimize import least_squares

    T, its, residual = newton

    def fun(x: np.ndarray) -> np.ndarray:
        return leg_lengths(sp, make_transform(rotvec_to_matrix(x[3:]), x[:3])) - lengths

    x0 = np.concatenate([start[:3, 3], matrix_to_rotvec(start[:3, :3])])
    sol = least_squares(
        fun, x0, method="lm", xtol=LM_TOL, ftol=LM_TOL, gtol=LM_TOL, max_nfev=LM_MAX_EVALUATIONS
    )
    T_ls = make_transform(rotvec_to_matrix(sol.x[3:]), sol.x[:3])
    polished, its2, residuals2 = _newton([sp], lengths[None], T_ls[None])  # polish to FK_TOL
    T2, residual2 = polished[0], float(residuals2[0])
    total = its + int(sol.nfev) + int(its2[0])
    if residual2 < FK_TOL:
        return FKResult(T2, FKStatus.CONVERGED_FALLBACK, total, residual2)
    best = (T2, residual2) if residual2 <= residual else (T, residual)
    return FKResult(best[0], FKStatus.FAILED, total, best[1])
