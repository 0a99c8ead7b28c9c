"""CasADi expressions of the chain's kinematics and statics, for the optimisers.

The same equations as :mod:`kinematics` and :mod:`statics`, written for CasADi SX
symbols and evaluated in the base frame; ``test/core/test_symbolic.py`` checks them against
the numpy core at random poses. A plate pose is a pair ``(R, p)``: a (3, 3) rotation and
a (3, 1) position, both base frame. Wrench order [moment; force], as in :mod:`statics`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from assembler_ros.core import compiled
from assembler_ros.core._casadi import ca
from assembler_ros.core.config import AssemblerConfig, SPGeometry
from assembler_ros.core.kinematics import ROTATION_CONSTRAINTS, leg_up_implied
from assembler_ros.core.locks import LegLocks

Pose = tuple[ca.SX, ca.SX]  # (R (3, 3), p (3, 1)) in the base frame


def cayley(w: ca.SX) -> ca.SX:
    """Rotation from a Gibbs vector w = tan(angle / 2) * axis (Cayley transform):

        R = I + 2 ([w] + [w]^2) / (1 + w . w)

    Rational and smooth everywhere (no 0/0 at the identity, unlike Rodrigues), so
    IPOPT gets exact, well-behaved derivatives for rotations up to nearly pi.
    """
    K = ca.skew(w)
    return ca.SX.eye(3) + 2 * (K + K @ K) / (1 + ca.dot(w, w))


def sp_legs(sp: SPGeometry, bottom: Pose, top: Pose) -> tuple[ca.SX, ca.SX]:
    """Base-frame bottom joints b (6, 3) and leg vectors L = t - b (6, 3) of one SP."""
    (Rb, pb), (Rt, pt) = bottom, top
    b = (Rb @ sp.joints_bottom.T + ca.repmat(pb, 1, 6)).T
    t = (Rt @ sp.joints_top.T + ca.repmat(pt, 1, 6)).T
    return b, t - b


def sp_constraints(sp: SPGeometry, bottom: Pose, top: Pose) -> dict[str, ca.SX]:
    """The SP-frame validity constraints as base-frame expressions, each >= 0 when met.

    Same names and values as :func:`kinematics.sp_margins` (the angle and leg-up
    constraints are rotated into the base frame, which leaves the dot products alone):

    - leg_length_min / max: |L| - L_min, L_max - |L|
    - bottom_angle: L_hat . (R_b L_rest_hat) - cos(theta_max)
    - top_angle: L_hat . (R_t L_rest_hat) - cos(theta_max), since R_b R_bt = R_t
    - leg_up: L . (R_b e_z)
    - plate_rotation_k: (R_b^T R_t)[k, k] = R_b[:, k] . R_t[:, k], minus cos(theta_R_max)
    """
    (Rb, _), (Rt, _) = bottom, top
    _, L = sp_legs(sp, bottom, top)
    length = ca.sqrt(ca.sum2(L * L))
    rest = sp.rest_legs / np.linalg.norm(sp.rest_legs, axis=1, keepdims=True)
    cos_max = float(np.cos(sp.angle_max))
    out = {
        "leg_length_min": length - sp.length_min,
        "leg_length_max": sp.length_max - length,
        "bottom_angle": ca.sum2(L * (Rb @ rest.T).T) / length - cos_max,
        "top_angle": ca.sum2(L * (Rt @ rest.T).T) / length - cos_max,
        "leg_up": L @ Rb[:, 2],
    }
    cos_rot = float(np.cos(sp.rotation_max))
    for k, axis in enumerate("xyz"):
        out[f"plate_rotation_{axis}"] = ca.dot(Rb[:, k], Rt[:, k]) - cos_rot
    return out


def gravity_wrench(mass, point: ca.SX, g: np.ndarray) -> ca.SX:
    """G_m(c) = [c x (m g); m g] (6, 1) for a point (3, 1)."""
    f = mass * ca.DM(g)
    return ca.vertcat(ca.cross(point, f), f)


def sp_loads_and_jacobians(
    config: AssemblerConfig, plates: list[Pose], payload_mass, payload_point
) -> tuple[list[ca.SX], list[ca.SX]]:
    """Per SP: the carried wrench W_i (6, 1) and Jt_i (6, 6), as in :mod:`statics`.

    Args:
        plates: N + 1 plate poses, base first.
        payload_mass: kg (a number or a symbol); payload_point: (3, 1) m, end-effector frame.
    Returns:
        (W, Jt): leg forces tau_i solve Jt_i tau_i = -W_i (compression positive).
    """
    n, g = config.num_sps, config.gravity
    legs = [sp_legs(config.sp(i), plates[i], plates[i + 1]) for i in range(n)]
    units = [L / ca.repmat(ca.sqrt(ca.sum2(L * L)), 1, 3) for _, L in legs]

    def motors_of(i):
        b = legs[i][0]
        return sum(
            gravity_wrench(config.motor_mass, (b[j, :] + config.motor_cog * units[i][j, :]).T, g)
            for j in range(6)
        )

    def shafts_of(i):
        b, L = legs[i]
        t = b + L
        return sum(
            gravity_wrench(config.shaft_mass, (t[j, :] - config.shaft_cog * units[i][j, :]).T, g)
            for j in range(6)
        )

    R_ee, p_ee = plates[n]
    acc = gravity_wrench(payload_mass, R_ee @ payload_point + p_ee, g)
    W: list[ca.SX] = [None] * n  # type: ignore[list-item]
    for i in range(n - 1, -1, -1):
        acc = (
            acc
            + gravity_wrench(float(config.plate_masses[i + 1]), plates[i + 1][1], g)
            + shafts_of(i)
        )
        if i + 1 < n:
            acc = acc + motors_of(i + 1)
        W[i] = acc
    Jt = []
    for (b, _), u in zip(legs, units):
        cols = [ca.vertcat(ca.cross(b[j, :].T, u[j, :].T), u[j, :].T) for j in range(6)]
        Jt.append(ca.horzcat(*cols))
    return W, Jt


@dataclasses.dataclass(frozen=True)
class Rows:
    """NLP constraint rows lb <= g <= ub; cosine: mask of the rows measured in cosines (leg
    angles, eqs. 9-10, and plate rotations, eq. 12), whose lower bound a caller may raise
    to keep a safety margin from those curved bounds."""

    g: ca.SX
    lb: np.ndarray
    ub: np.ndarray
    cosine: np.ndarray
    lengths: np.ndarray  # (N, 6): the row of each leg's squared length, flat leg order

    def lower(self, cosine_margin: float = 0.0) -> np.ndarray:
        """lb with the cosine rows raised by ``cosine_margin``."""
        return np.where(self.cosine, self.lb + cosine_margin, self.lb)

    def bounds(
        self, cosine_margin: float = 0.0, locks: LegLocks = LegLocks()
    ) -> tuple[np.ndarray, np.ndarray]:
        """(lb, ub): :meth:`lower`, and every locked leg's squared length pinned to its
        held length squared (lb = ub = L^2)."""
        lb, ub = self.lower(cosine_margin), self.ub.copy()
        for k, length in locks.held:
            lb[self.lengths.flat[k]] = ub[self.lengths.flat[k]] = length * length
        return lb, ub


def validity_rows(config: AssemblerConfig, plates: list[Pose]) -> Rows:
    """Every SP's validity constraints as optimiser rows: one two-sided bound on each
    squared leg length (M10), both leg angles, the plate rotations, and leg-up only where
    the bottom-angle bound does not already imply it (:func:`kinematics.leg_up_implied`)."""
    g, lb, ub, cosine = [], [], [], []
    lengths = []

    def add(expr: ca.SX, low: float, high: float = np.inf, is_cosine: bool = False) -> None:
        g.append(expr)
        lb.append(np.full(expr.numel(), low))
        ub.append(np.full(expr.numel(), high))
        cosine.append(np.full(expr.numel(), is_cosine))

    for i in range(config.num_sps):
        sp = config.sp(i)
        cons = sp_constraints(sp, plates[i], plates[i + 1])
        _, L = sp_legs(sp, plates[i], plates[i + 1])
        lengths.append(sum(len(b) for b in lb) + np.arange(6))
        add(ca.sum2(L * L), sp.length_min**2, sp.length_max**2)
        add(cons["bottom_angle"], 0.0, is_cosine=True)
        add(cons["top_angle"], 0.0, is_cosine=True)
        for name in ROTATION_CONSTRAINTS:
            add(cons[name], 0.0, is_cosine=True)
        if not leg_up_implied(sp):
            add(cons["leg_up"], 0.0)
    return Rows(
        ca.vertcat(*g),
        np.concatenate(lb),
        np.concatenate(ub),
        np.concatenate(cosine),
        np.array(lengths),
    )


def equilibrium_rows(
    config: AssemblerConfig,
    plates: list[Pose],
    tau: ca.SX,
    force_scale: float,
    payload_mass,
    payload_point,
) -> ca.SX:
    """(6N,) rows that are zero in equilibrium: (Jt_i tau_i + W_i) / force_scale per SP,
    with tau the leg forces divided by force_scale."""
    W, Jt = sp_loads_and_jacobians(config, plates, payload_mass, payload_point)
    return ca.vertcat(
        *[
            (Jt[i] @ tau[6 * i : 6 * i + 6] * force_scale + W[i]) / force_scale
            for i in range(config.num_sps)
        ]
    )


IPOPT_TOL = 1e-8  # scaled KKT tolerance
IPOPT_MU_INIT = 1e-2  # monotone barrier from a small start: fewest iterations in our measurements
WARM_PUSH = 1e-9  # how far a warm start is pushed inside its bounds (IPOPT's default: 1e-3)
CONSTRAINT_TOL = 1e-10  # m / cosine / scaled N: keeps solver forces within 1e-6 N of numpy


def ipopt(
    name: str,
    nlp: dict,
    max_iter: int,
    tol: float = IPOPT_TOL,
    constraint_tol: float = CONSTRAINT_TOL,
    mu_init: float = IPOPT_MU_INIT,
    warm_start: bool = False,
    plain_mumps: bool = False,
    extra: dict[str, bool | int | float | str] | None = None,
) -> ca.Function:
    """A quiet IPOPT solver for an NLP dict (monotone barrier from ``mu_init``), on the NLP's
    compiled functions when a C compiler is at hand and ``ASSEMBLER_CASADI_COMPILE`` is not
    0, else on CasADi's interpreter (:mod:`compiled`). ``plain_mumps``: MUMPS without its
    automatic scalings and choice of ordering, for an NLP measured to keep its optima so."""
    opts: dict[str, bool | int | float | str] = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iter,
        "ipopt.tol": tol,
        "ipopt.constr_viol_tol": constraint_tol,
        "ipopt.mu_init": mu_init,
        # no iterative refinement of the linear solves: 0.88x OPT time, the same optimum on
        # 600 of 600 dataset goals (bench/experiments/ipopt_options.py)
        "ipopt.fast_step_computation": "yes",
    }
    if plain_mumps:  # no row/column or permutation scaling (redone at every factorization), AMD
        opts.update(
            {
                "ipopt.mumps_scaling": 0,
                "ipopt.mumps_permuting_scaling": 0,
                "ipopt.mumps_pivot_order": 0,
            }
        )
    if warm_start:  # start from the given primal and multipliers (lam_x0, lam_g0), barely pushed
        opts.update(
            {
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": WARM_PUSH,
                "ipopt.warm_start_slack_bound_push": WARM_PUSH,
                "ipopt.warm_start_mult_bound_push": WARM_PUSH,
            }
        )
    opts.update(extra or {})  # e.g. options under trial
    return compiled.nlpsol(name, nlp, opts)
