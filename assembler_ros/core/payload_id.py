"""Payload identification: the payload's mass and centre of mass from the load cells.

Leg forces are affine in the payload parameters theta = [m, m c_x, m c_y, m c_z] (kg, kg m;
c the payload's centre of mass in the end-effector frame, plate N's):

    forces(T) = b(T) + A(T) theta

with b the statics at payload mass 0 and A from the payload's gravity wrench

    W_p = [(p_N + R_N c) x (m g); m g] = m [p_N x g; g] + [(R_N (m c)) x g; 0].

At one pose the component of c along gravity (the end-effector-frame direction
R_N^T g / |g|) moves no leg force: poses held at different tilts make it observable.
:func:`identify_payload` fits theta by weighted least squares over poses the robot held
still (:func:`held_poses` cuts them from a recording), fixes any unseen direction of c to
the prior (the configured payload point) and says which components were identified;
:func:`identification_goals` gives three end-effector poses that see every component.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from assembler_ros.core.chain import compose
from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.joints import LEGS_PER_SP
from assembler_ros.core.statics import leg_forces, leg_jacobian, leg_joints
from assembler_ros.core.transforms import (
    cross,
    make_transform,
    rotvec_to_matrix,
    transform_to_taa,
)

FORCE_RESOLUTION = 1e-3  # N: the load cells' CAN resolution (1 mN), the least sigma of a mean
# rad: poses whose end-effector-frame gravity directions all lie within this of one line
# cannot see the centre of mass along it (its leverage over the legs is below sin(this))
MIN_TILT = math.radians(1.0)
# of a unit unseen direction: an end-effector axis it leans on by more than this is not
# identified. An identified one still takes up to this x the prior's error along the unseen
# direction (0.1 mm per 0.1 m), which its sigma leaves out; a level end effector measured by
# FK leans ~1e-5
AXIS_TOL = 1e-3
# a mass within this many sigma of 0 is no payload, one below -this many refused (at 3 an
# empty end effector would be refused once in ~700 identifications)
MASS_SIGMAS = 5.0
CONDITION_MAX = 1e12  # of the weighted normal matrix: above it the fit is refused as singular
DEFAULT_TILT = 0.35  # rad, identification_goals' tilt (20 deg): com sigma ~ 1 / sin(tilt)
HOLD_LENGTH_TOL = 2e-4  # m: a hold ends where any leg leaves its first length by more
HOLD_SETTLE = 0.5  # s dropped at a hold's start (the motion's ring-down)
HOLD_MIN_DURATION = 0.5  # s of readings, after the settle, for a hold to count
_SCAN = 64  # samples compared at once while looking for a hold's end


@dataclasses.dataclass(frozen=True)
class HeldPose:
    """Mean load-cell readings while the robot held still at one pose.

    Attributes:
        T_base_plate: (N + 1, 4, 4) measured plate poses (FK of the measured lengths).
        forces: (N, 6) N, mean reading of each leg over the hold, load-cell offsets removed.
        std: (N, 6) N, standard deviation of one reading of each leg over the hold.
        samples: readings averaged.
        span: (first, last) reading's stamp, s; NaN when not from a recording.
    """

    T_base_plate: np.ndarray
    forces: np.ndarray
    std: np.ndarray
    samples: int
    span: tuple[float, float] = (math.nan, math.nan)


@dataclasses.dataclass(frozen=True)
class PayloadEstimate:
    """What the load cells say about the payload.

    Attributes:
        status: "ok" or "refused".
        message: one line: what was identified, or why refused (naming what is missing).
        mass: kg (NaN when refused; 0 when the fit is within MASS_SIGMAS of no payload,
            the fitted value then in ``message``).
        mass_std: kg, 1 sigma.
        com: (3,) m, end-effector frame. Along an unseen direction it is the prior's, so a
            component not identified is the prior's where that direction is its axis (the
            usual case: the end effector held at one tilt about its own z), and otherwise
            the prior along the unseen direction combined with the readings across it.
        com_std: (3,) m, 1 sigma; NaN where not identified.
        identified: (3,) bool, which com components (end-effector x, y, z) are identified.
        unobservable: (k, 3) unit directions (end-effector frame) of com the poses cannot
            see (k = 0 when every direction is seen; the sign is arbitrary).
        covariance: (4, 4) of theta = [m, m c] (kg^2, kg^2 m, kg^2 m^2); NaN when refused.
        residual_rms: N, RMS of measured - fitted forces over every leg and pose.
        poses: held poses used.
        samples: readings behind them.
    """

    status: str
    message: str
    mass: float
    mass_std: float
    com: np.ndarray
    com_std: np.ndarray
    identified: np.ndarray
    unobservable: np.ndarray
    covariance: np.ndarray
    residual_rms: float
    poses: int
    samples: int

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_document(self, held: Sequence[HeldPose] = ()) -> dict[str, Any]:
        """The JSON payload-estimate document (msg_docs/payload_id.md); NaN as null. ``held``:
        the poses it came from, listed as ``holds`` (their spans, readings and plate N)."""
        return {
            "status": self.status,
            "message": self.message,
            "mass_kg": _num(self.mass),
            "mass_std_kg": _num(self.mass_std),
            "com_m": [_num(x) for x in self.com],
            "com_std_m": [_num(x) for x in self.com_std],
            "identified": [bool(x) for x in self.identified],
            "unobservable": [[float(x) for x in u] for u in self.unobservable],
            "covariance": [[_num(x) for x in row] for row in self.covariance],
            "residual_rms_n": _num(self.residual_rms),
            "poses": self.poses,
            "samples": self.samples,
            "holds": [
                {
                    "t_start": _num(h.span[0]),
                    "t_end": _num(h.span[1]),
                    "samples": int(h.samples),
                    "end_effector": transform_to_taa(np.asarray(h.T_base_plate)[-1]).tolist(),
                }
                for h in held
            ],
        }


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def payload_unit_wrenches(T_base_ee: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The payload's gravity wrench per unit of each theta component:

        W_p = sum_j theta_j w_j,   w_0 = [p_N x g; g],   w_{1+k} = [(R_N e_k) x g; 0]

    Args:
        T_base_ee: (4, 4) the end-effector (plate N) pose, base frame.
        g: (3,) m/s^2, base frame.
    Returns:
        (6, 4) wrenches [moment; force] (base frame, about the base origin) in columns.
    """
    w = np.zeros((6, 4))
    w[:3, 0] = np.cross(T_base_ee[:3, 3], g)
    w[3:, 0] = g
    w[:3, 1:] = cross(T_base_ee[:3, :3].T, g).T
    return w


def payload_regressor(
    config: AssemblerConfig, T_base_plate: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """b and A of forces = b + A theta at one stack, every SP carrying the payload:

        Jt_i b_i = -W_i(m = 0),   Jt_i A_i = -[w_0 .. w_3]      (SP i = 0 .. N-1)

    The description's payload fields are ignored: the payload is what is identified.

    Args:
        T_base_plate: (N + 1, 4, 4) plate poses, base frame.
    Returns:
        (b (6N,) N, A (6N, 4) N per kg / per kg m), rows in flat leg order. Singular leg
        geometry raises numpy.linalg.LinAlgError.
    """
    T = np.asarray(T_base_plate, dtype=float)
    b = leg_forces(_massless(config), T)
    w = payload_unit_wrenches(T[-1], config.gravity)
    Jt = leg_jacobian(*leg_joints(config, T))
    A = np.linalg.solve(Jt, -np.broadcast_to(w, (config.num_sps, 6, 4)))
    return b.ravel(), A.reshape(-1, 4)


@functools.lru_cache(maxsize=8)  # configs hash by identity; replace() validates again
def _massless(config: AssemblerConfig) -> AssemblerConfig:
    return config.replace(payload_mass=0.0)


def unseen_directions(T_base_ee: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Directions of com the poses cannot see: the eigenvectors of

        S = sum_p (I - d_p d_p^T),   d_p = R_{N,p}^T g / |g|

    (the end-effector-frame gravity directions) with eigenvalue below sin^2(MIN_TILT). A
    single orientation leaves d itself unseen (S d = 0); any pose tilted by more than
    MIN_TILT from the others sees every direction.

    Args:
        T_base_ee: (P, 4, 4) end-effector poses, base frame.
        g: (3,) m/s^2, base frame.
    Returns:
        (k, 3) unit vectors, end-effector frame, k in {0, 1}; each signed so that its
        largest component is positive.
    """
    d = np.einsum("pji,j->pi", T_base_ee[:, :3, :3], g / np.linalg.norm(g))
    S = len(d) * np.eye(3) - d.T @ d
    lam, vec = np.linalg.eigh(S)
    out = vec[:, lam < math.sin(MIN_TILT) ** 2].T
    return out * np.sign(out[np.arange(len(out)), np.abs(out).argmax(axis=1)])[:, None]


def identify_payload(
    config: AssemblerConfig, held: Sequence[HeldPose], prior_point: np.ndarray | None = None
) -> PayloadEstimate:
    """Mass and centre of mass by weighted least squares over the held poses:

        min_theta  sum_p sum_legs ((f_p - b_p - A_p theta) / sigma_p)^2
        subject to u . (m c) = m (u . c_prior)   for each unseen direction u

    with sigma_p = max(std_p / sqrt(samples_p), FORCE_RESOLUTION) the sigma of each mean
    reading. The covariance is the fit's, scaled by the reduced chi-square where that is
    above 1 (readings the model explains worse than their noise widen it). A unit
    direction u is snapped onto the end-effector axes it leans on by at most AXIS_TOL for
    the constraint, so an unseen axis takes exactly the prior's value. A mass within
    MASS_SIGMAS sigma of 0 identifies no centre of mass; one below -MASS_SIGMAS sigma is
    refused (the offsets or the description are off).

    Args:
        held: the held poses (:func:`held_poses`).
        prior_point: (3,) m, end-effector frame, for what the poses cannot see; None: the
            description's payload point.
    Returns:
        PayloadEstimate; "refused" for no poses, singular statics or a fit without a
        unique answer, or a negative mass. Malformed poses raise ValueError naming them.
    """
    n = config.num_sps
    prior = np.asarray(config.payload_point if prior_point is None else prior_point, dtype=float)
    if finite_array(prior, (3,)) is None:
        raise ValueError(f"prior point: expected 3 finite numbers (m), got {prior.tolist()}")
    for p, h in enumerate(held):
        _check_held(h, n, p)
    samples = sum(h.samples for h in held)
    if not held:
        return _refused(prior, 0, 0, "no held poses: need at least one")
    b, A, sigma = [], [], []
    for p, h in enumerate(held):
        try:
            b_p, A_p = payload_regressor(config, h.T_base_plate)
        except np.linalg.LinAlgError:
            return _refused(prior, len(held), samples, f"pose {p}: singular leg geometry")
        b.append(b_p)
        A.append(A_p)
        sigma.append(np.maximum(np.ravel(h.std) / math.sqrt(h.samples), FORCE_RESOLUTION))
    y = np.concatenate([np.ravel(h.forces) for h in held]) - np.concatenate(b)
    A_all, s = np.concatenate(A), np.concatenate(sigma)
    unseen = unseen_directions(np.array([h.T_base_plate[-1] for h in held]), config.gravity)
    Z = _constraint_basis(unseen, prior)  # the constraints are homogeneous: theta = Z z
    Aw = (A_all @ Z) / s[:, None]
    H = Aw.T @ Aw
    if np.linalg.cond(H) > CONDITION_MAX:
        return _refused(prior, len(held), samples, "the held poses do not determine the payload")
    theta = Z @ np.linalg.solve(H, Aw.T @ (y / s))
    fitted = A_all @ theta
    chi2 = float(np.sum(((y - fitted) / s) ** 2))
    dof = len(y) - Z.shape[1]
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    cov = scale * Z @ np.linalg.inv(H) @ Z.T
    residual_rms = float(np.sqrt(np.mean((y - fitted) ** 2)))
    m, m_std = float(theta[0]), float(math.sqrt(cov[0, 0]))
    seen_axes = np.all(np.abs(unseen) <= AXIS_TOL, axis=0)
    nan3 = np.full(3, np.nan)
    common = dict(
        mass_std=m_std,
        unobservable=unseen,
        covariance=cov,
        residual_rms=residual_rms,
        poses=len(held),
        samples=samples,
    )
    fit = (
        f"{len(held)} poses, {samples} readings, residual RMS {residual_rms:.3f} N"
        f"{_fit_note(chi2, dof)}"
    )
    if m < -MASS_SIGMAS * m_std:
        return _refused(
            prior,
            len(held),
            samples,
            f"mass {m:.4f} +- {m_std:.4f} kg is negative: the load-cell offsets or the robot "
            f"description's masses are off ({fit})",
        )
    if m <= MASS_SIGMAS * m_std:
        return PayloadEstimate(
            status="ok",
            message=f"mass {m:.4f} +- {m_std:.4f} kg: no payload distinguishable from none "
            f"(taken as 0 kg), centre of mass not identified ({fit})",
            mass=0.0,  # what the planner and the monitor should model; the fit is in message
            com=prior.copy(),
            com_std=nan3,
            identified=np.zeros(3, dtype=bool),
            **common,
        )
    com = theta[1:] / m
    for u in _snap(unseen):  # an unseen axis: exactly the prior's, not that to rounding
        if np.count_nonzero(u) == 1:
            com[u != 0] = prior[u != 0]
    J = np.concatenate([-com[:, None], np.eye(3)], axis=1) / m  # d c / d theta
    com_std = np.full(3, np.nan)
    com_std[seen_axes] = np.sqrt(np.diag(J @ cov @ J.T)[seen_axes])
    return PayloadEstimate(
        status="ok",
        message=f"mass {m:.4f} +- {m_std:.4f} kg, centre of mass "
        f"{_describe_com(com, com_std, seen_axes)} m (end-effector frame){_unseen_note(unseen)}"
        f" ({fit})",
        mass=m,
        com=com,
        com_std=com_std,
        identified=seen_axes,
        **common,
    )


def _check_held(h: HeldPose, n: int, p: int) -> None:
    """ValueError naming pose ``p`` where a field has the wrong shape or a bad value."""
    checks = (
        ("T_base_plate", finite_array(h.T_base_plate, (n + 1, 4, 4)) is not None, "(N + 1, 4, 4)"),
        ("forces", finite_array(h.forces, (n, LEGS_PER_SP)) is not None, "(N, 6) finite N"),
        (
            "std",
            (s := finite_array(h.std, (n, LEGS_PER_SP))) is not None and bool(np.all(s >= 0)),
            "(N, 6) finite N >= 0",
        ),
        (
            "samples",
            isinstance(h.samples, (int, np.integer)) and h.samples >= 1,
            "a count >= 1",
        ),
    )
    for name, ok, want in checks:
        if not ok:
            raise ValueError(f"held pose {p}: {name} must be {want} (N = {n} SPs)")


def _constraint_basis(unseen: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """(4, 4 - k) orthonormal basis of the theta satisfying the homogeneous constraints
    u_s . (m c) - m (u_s . c_prior) = 0, u_s the snapped unseen directions."""
    if not len(unseen):
        return np.eye(4)
    C = np.concatenate([-(_snap(unseen) @ prior)[:, None], _snap(unseen)], axis=1)
    _, _, Vt = np.linalg.svd(C)
    return Vt[len(unseen) :].T


def _snap(unseen: np.ndarray) -> np.ndarray:
    """Unseen directions with components of at most AXIS_TOL set to 0, renormalised."""
    u = np.where(np.abs(unseen) <= AXIS_TOL, 0.0, unseen)
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _refused(prior: np.ndarray, poses: int, samples: int, why: str) -> PayloadEstimate:
    nan = math.nan
    return PayloadEstimate(
        status="refused",
        message=why,
        mass=nan,
        mass_std=nan,
        com=prior.copy(),
        com_std=np.full(3, nan),
        identified=np.zeros(3, dtype=bool),
        unobservable=np.zeros((0, 3)),
        covariance=np.full((4, 4), nan),
        residual_rms=nan,
        poses=poses,
        samples=samples,
    )


def _describe_com(com: np.ndarray, com_std: np.ndarray, identified: np.ndarray) -> str:
    return (
        "["
        + ", ".join(
            f"{c:.4f} +- {s:.4f}" if ok else f"{c:.4f} (not identified)"
            for c, s, ok in zip(com, com_std, identified)
        )
        + "]"
    )


def _unseen_note(unseen: np.ndarray) -> str:
    if not len(unseen):
        return ""
    u = np.round(unseen[0], 3).tolist()
    return f"; unseen along {u}: every pose held the end effector at one tilt"


def _fit_note(chi2: float, dof: int) -> str:
    """' (readings 3.1x their noise)' where the fit is clearly worse than the noise."""
    if dof <= 0 or chi2 <= 4.0 * dof:
        return ""
    return f", {math.sqrt(chi2 / dof):.1f}x the readings' noise"


def held_poses(
    config: AssemblerConfig,
    stamps: np.ndarray,
    lengths: np.ndarray,
    forces: np.ndarray,
    offsets: np.ndarray | None = None,
    length_tol: float = HOLD_LENGTH_TOL,
    settle: float = HOLD_SETTLE,
    min_duration: float = HOLD_MIN_DURATION,
) -> list[HeldPose]:
    """The holds of a recording, each averaged and its pose solved by FK.

    A hold is a run of readings over which no leg leaves the run's first length by more
    than ``length_tol``; its first ``settle`` s are dropped and it counts when at least
    ``min_duration`` s (and 2 readings) remain. Each hold's mean lengths are solved by FK
    (``core.fk``), warm-started from the previous hold's pose (the rest pose first).

    Args:
        stamps: (K,) s, strictly increasing.
        lengths: (K, 6N) m, flat leg order.
        forces: (K, 6N) N, raw load-cell readings, compression positive.
        offsets: (6N,) N subtracted from every reading (the load cells' zero); None: 0.
        length_tol: m; settle, min_duration: s.
    Returns:
        The holds in time order. ValueError for malformed arrays (naming the first bad
        reading) or a hold whose lengths no pose has.
    """
    k_legs = LEGS_PER_SP * config.num_sps
    t = _recording_array(stamps, (-1,), "stamps")
    K = len(t)
    L = _recording_array(lengths, (K, k_legs), "lengths")
    F = _recording_array(forces, (K, k_legs), "forces")
    if K > 1 and np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 1
        raise ValueError(f"stamps must increase: reading {k} at {t[k]} s after {t[k - 1]} s")
    zero = np.zeros(k_legs) if offsets is None else _recording_array(offsets, (k_legs,), "offsets")
    limits = {"length_tol": length_tol, "settle": settle, "min_duration": min_duration}
    for name, v in limits.items():
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v}")
    out: list[HeldPose] = []
    rel = None
    for i, j in _still_runs(L, length_tol):
        keep = i + int(np.searchsorted(t[i:j], t[i] + settle))
        if j - keep < 2 or t[j - 1] - t[keep] < min_duration:
            continue
        mean_lengths = L[keep:j].mean(axis=0).reshape(config.num_sps, LEGS_PER_SP)
        fk = chain_forward_kinematics(config.sps, mean_lengths, rel)
        failed = [f"SP {s} ({r.status.value})" for s, r in enumerate(fk) if not r.ok]
        if failed:
            raise ValueError(
                f"hold {t[keep]:.3f}-{t[j - 1]:.3f} s: no pose has its leg lengths: "
                + ", ".join(failed)
            )
        rel = np.array([r.T_bottom_top for r in fk])
        readings = F[keep:j] - zero
        out.append(
            HeldPose(
                T_base_plate=compose(rel),
                forces=readings.mean(axis=0).reshape(config.num_sps, LEGS_PER_SP),
                std=readings.std(axis=0, ddof=1).reshape(config.num_sps, LEGS_PER_SP),
                samples=j - keep,
                span=(float(t[keep]), float(t[j - 1])),
            )
        )
    return out


def _recording_array(value: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` (-1: any length) with only finite numbers;
    ValueError naming the first non-finite reading otherwise."""
    a = np.asarray(value, dtype=float)
    if a.ndim != len(shape) or any(w not in (-1, s) for w, s in zip(shape, a.shape)):
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{name}: reading {tuple(int(x) for x in bad[0])} is not finite")
    return a


def _still_runs(L: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """[(i, j), ...]: consecutive runs L[i:j] within ``tol`` of L[i] on every leg."""
    runs, i, K = [], 0, len(L)
    while i < K:
        j = i + 1
        while j < K:
            block = np.abs(L[j : j + _SCAN] - L[i]).max(axis=1) > tol
            if block.any():
                j += int(np.argmax(block))
                break
            j += len(block)
        runs.append((i, j))
        i = j
    return runs


def identification_goals(
    T_base_ee: np.ndarray, tilt: float = DEFAULT_TILT, gravity: np.ndarray | None = None
) -> np.ndarray:
    """Three end-effector goals that see every com component: the given pose, and the same
    position with the orientation turned by ``tilt`` about two horizontal axes

        R_1 = Rot(a_1, tilt) R,  R_2 = Rot(a_2, tilt) R,   a_1 = x_h, a_2 = g_hat x a_1

    (x_h the base x axis made horizontal), so the end-effector-frame gravity directions of
    the three span the space (:func:`unseen_directions` finds none).

    Args:
        T_base_ee: (4, 4) end-effector pose, base frame.
        tilt: rad, in (0, pi / 2].
        gravity: (3,) base frame; None: -z.
    Returns:
        (3, 6) TAA goals [x y z rx ry rz] (m, rad, base frame).
    """
    T = finite_array(T_base_ee, (4, 4))
    if T is None:
        raise ValueError("end-effector pose: expected a finite (4, 4) transform")
    if not (math.isfinite(tilt) and 0 < tilt <= math.pi / 2):
        raise ValueError(f"tilt must be in (0, pi/2] rad, got {tilt}")
    g = np.array([0.0, 0.0, -1.0]) if gravity is None else np.asarray(gravity, dtype=float)
    g_hat = g / np.linalg.norm(g)
    a1 = next(
        v / np.linalg.norm(v)
        for v in (e - (e @ g_hat) * g_hat for e in np.eye(3))
        if np.linalg.norm(v) > 0.5
    )
    a2 = np.cross(g_hat, a1)
    R, p = T[:3, :3], T[:3, 3]
    return np.array(
        [
            transform_to_taa(make_transform(Q @ R, p))
            for Q in (np.eye(3), rotvec_to_matrix(tilt * a1), rotvec_to_matrix(tilt * a2))
        ]
    )
