"""The paper's OPT QCQP as it stands (Section 3.4), with NOTES.md's statics.

Every quantity is a variable tied by its defining equality, as in the paper:
plate rotation columns and positions (M3, M4, M6, M13), SP-frame poses (M5, M7), joint
positions (M8), leg vectors, lengths (M1) and CoGs (M9, multiplied through), the leg
Jacobian columns (M15, multiplied through), the carried wrenches (eqs. 17-18 read as in
NOTES.md) and the leg forces with Jt tau = -W in place of M16-M17; the validity
constraints M10-M12, (23), (24); the epigraph (M16) and objective (M14), M18 on request.
Forces and wrenches are scaled by ``formulation.FORCE_SCALE`` as in the reduced model, so the
benchmark compares formulations, not scalings. Used through ``opt.optimise(...,
formulation="literal")``, which applies the same refinement scheme to both.
"""

from __future__ import annotations

import functools

import numpy as np

from assembler_ros.core import symbolic
from assembler_ros.core._casadi import ca
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.formulation import FORCE_SCALE, OptOptions, force_bounds, initial_forces
from assembler_ros.core.transforms import make_transform


class _Vars:
    """Collects decision variables and the equalities/inequalities between them."""

    def __init__(self) -> None:
        self.syms: list[ca.SX] = []
        self.slices: dict[str, slice] = {}  # name -> where the variable sits in x
        self._size = 0
        self.g: list[ca.SX] = []
        self.lbg: list[np.ndarray] = []
        self.ubg: list[np.ndarray] = []

    def add(self, name: str, rows: int, cols: int = 1) -> ca.SX:
        s = ca.SX.sym(name, rows, cols)
        self.syms.append(ca.vec(s))
        self.slices[name] = slice(self._size, self._size + rows * cols)
        self._size += rows * cols
        return s

    def eq(self, expr: ca.SX) -> None:
        self.ineq(expr, 0.0, 0.0)

    def ineq(self, expr: ca.SX, lb: float, ub: float) -> None:
        e = ca.vec(expr)
        self.g.append(e)
        self.lbg.append(np.full(e.numel(), lb))
        self.ubg.append(np.full(e.numel(), ub))


def _gravity(mass, point: ca.SX, g: np.ndarray) -> ca.SX:
    f = mass * ca.DM(g)
    return ca.vertcat(ca.cross(point, f), f)


class LiteralModel:
    """The literal QCQP for one Assembler, with a function giving consistent initial values."""

    def __init__(self, config: AssemblerConfig):
        self.config = config
        n, grav = config.num_sps, config.gravity
        v = _Vars()
        goal_c1, goal_c2, goal_p = (
            ca.SX.sym("goal_c1", 3),
            ca.SX.sym("goal_c2", 3),
            ca.SX.sym("goal_p", 3),
        )
        payload_mass, payload_point = ca.SX.sym("payload_mass"), ca.SX.sym("payload_point", 3)
        params = ca.vertcat(goal_c1, goal_c2, goal_p, payload_mass, payload_point)

        # Plates: rotation columns and positions (M3, M4), base (M6), end effector (M13).
        C1 = [v.add(f"c1_{i}", 3) for i in range(n + 1)]
        C2 = [v.add(f"c2_{i}", 3) for i in range(n + 1)]
        C3 = [v.add(f"c3_{i}", 3) for i in range(n + 1)]
        P = [v.add(f"p_{i}", 3) for i in range(n + 1)]
        R = [ca.horzcat(C1[i], C2[i], C3[i]) for i in range(n + 1)]
        drivers = ca.vertcat(*C1, *C2, *P)
        for i in range(n + 1):
            v.eq(C3[i] - ca.cross(C1[i], C2[i]))  # M3
            v.eq(
                ca.vertcat(
                    ca.dot(C1[i], C1[i]) - 1, ca.dot(C2[i], C2[i]) - 1, ca.dot(C1[i], C2[i])
                )
            )  # M4
        v.eq(ca.vertcat(P[0], C1[0] - ca.DM([1, 0, 0]), C2[0] - ca.DM([0, 1, 0])))  # M6
        v.eq(ca.vertcat(P[n] - goal_p, C1[n] - goal_c1, C2[n] - goal_c2))  # M13

        shafts_all, motors_all, taus = [], [], []
        init_parts: list[tuple[ca.SX, ...]] = []  # per SP, in the order its variables were added
        for i in range(n):
            sp = self.config.sp(i)
            B, A = ca.DM(sp.joints_bottom.T), ca.DM(sp.joints_top.T)  # (3, 6)
            rest = sp.rest_legs.T  # (3, 6)
            rest_norm = np.linalg.norm(rest, axis=0)
            pBP = v.add(f"pBP_{i}", 3)
            RBP = v.add(f"RBP_{i}", 3, 3)
            pBP_LT = v.add(f"pBP_LT_{i}", 3, 6)
            pG_LB = v.add(f"pG_LB_{i}", 3, 6)
            pG_LT = v.add(f"pG_LT_{i}", 3, 6)
            LG = v.add(f"LG_{i}", 3, 6)
            LBP = v.add(f"LBP_{i}", 3, 6)
            Llen = v.add(f"Llen_{i}", 6)
            cogLB = v.add(f"cogLB_{i}", 3, 6)
            cogLT = v.add(f"cogLT_{i}", 3, 6)
            J = v.add(f"Jt_{i}", 6, 6)
            v.eq(pBP - R[i].T @ (P[i + 1] - P[i]))  # M5
            v.eq(RBP - R[i].T @ R[i + 1])  # M7
            ones = ca.DM.ones(1, 6)
            v.eq(pBP_LT - (RBP @ A + pBP @ ones))  # M8
            v.eq(pG_LB - (R[i] @ B + P[i] @ ones))
            v.eq(pG_LT - (R[i + 1] @ A + P[i + 1] @ ones))
            v.eq(LG - (pG_LT - pG_LB))
            v.eq(LBP - (pBP_LT - B))
            v.eq(Llen * Llen - ca.sum1(LBP * LBP).T)  # M1
            for j in range(6):
                v.eq(Llen[j] * (cogLB[:, j] - pG_LB[:, j]) - config.motor_cog * LG[:, j])  # M9
                v.eq(Llen[j] * (pG_LT[:, j] - cogLT[:, j]) - config.shaft_cog * LG[:, j])
                v.eq(
                    Llen[j] * J[:, j] - ca.vertcat(ca.cross(pG_LB[:, j], LG[:, j]), LG[:, j])
                )  # M15
            v.ineq(Llen, sp.length_min, sp.length_max)  # M10
            cos_max = float(np.cos(sp.angle_max))
            v.ineq(
                ca.sum1(LBP * ca.DM(rest)).T - Llen * rest_norm * cos_max, 0.0, np.inf
            )  # M11 (eq. 9)
            v.ineq(
                ca.sum1(LBP * (RBP @ ca.DM(rest))).T - Llen * rest_norm * cos_max, 0.0, np.inf
            )  # M12
            v.ineq(pBP_LT[2, :] - B[2, :], 0.0, np.inf)  # (23)
            v.ineq(
                ca.vertcat(RBP[0, 0], RBP[1, 1], RBP[2, 2]), float(np.cos(sp.rotation_max)), np.inf
            )  # (24)
            shafts_all.append(cogLT)
            motors_all.append(cogLB)
            taus.append((J, v.add(f"tau_{i}", 6)))
            # Consistent initial values of this SP's auxiliaries from the driving variables.
            Rb = ca.horzcat(C1[i], C2[i], ca.cross(C1[i], C2[i]))
            Rt = ca.horzcat(C1[i + 1], C2[i + 1], ca.cross(C1[i + 1], C2[i + 1]))
            d_pBP = Rb.T @ (P[i + 1] - P[i])
            d_RBP = Rb.T @ Rt
            d_pBP_LT = d_RBP @ A + d_pBP @ ones
            d_LB = Rb @ B + P[i] @ ones
            d_LT = Rt @ A + P[i + 1] @ ones
            d_LG = d_LT - d_LB
            d_len = ca.sqrt(ca.sum1(d_LG * d_LG)).T
            d_u = d_LG / (ca.DM.ones(3, 1) @ d_len.T)
            d_J = ca.vertcat(
                *[ca.horzcat(*[ca.cross(d_LB[:, j], d_u[:, j]) for j in range(6)]), d_u]
            )
            init_parts.append(
                (
                    d_pBP,
                    d_RBP,
                    d_pBP_LT,
                    d_LB,
                    d_LT,
                    d_LG,
                    d_pBP_LT - B,
                    d_len,
                    d_LB + config.motor_cog * d_u,
                    d_LT - config.shaft_cog * d_u,
                    d_J,
                )
            )

        # Carried wrenches (eqs. 17-18 as in NOTES.md), scaled; Jt tau = -W.
        W = [v.add(f"W_{i}", 6) for i in range(n)]
        W_ee = _gravity(payload_mass, R[n] @ payload_point + P[n], grav)
        for i in range(n - 1, -1, -1):
            load = _gravity(float(config.plate_masses[i + 1]), P[i + 1], grav)
            load += sum(_gravity(config.shaft_mass, shafts_all[i][:, j], grav) for j in range(6))
            if i + 1 < n:
                load += sum(
                    _gravity(config.motor_mass, motors_all[i + 1][:, j], grav) for j in range(6)
                )
            above = W_ee if i == n - 1 else W[i + 1] * FORCE_SCALE
            v.eq((W[i] * FORCE_SCALE - above - load) / FORCE_SCALE)
        tmax = v.add("tau_max", 1)
        for i, (J, tau) in enumerate(taus):
            v.eq(J @ tau + W[i])  # NOTES.md statics in place of M16-M17 (both scaled)
            v.ineq(tmax - tau, 0.0, np.inf)  # M16
            v.ineq(tmax + tau, 0.0, np.inf)

        self.x = ca.vertcat(*v.syms)
        self._tau_slices = [v.slices[f"tau_{i}"] for i in range(n)]
        self.nlp = {"x": self.x, "p": params, "f": tmax, "g": ca.vertcat(*v.g)}
        self._lbg, self._ubg = np.concatenate(v.lbg), np.concatenate(v.ubg)
        self.n_plates = n + 1
        self._init_fun = self._initialiser(C1, C2, P, drivers, init_parts)

    def _initialiser(self, C1, C2, P, drivers, init_parts) -> ca.Function:
        """(drivers, scaled forces) -> every variable, in declaration order: plates
        (c1, c2, c3, p), then per SP its auxiliaries and tau, then W, then tau_max."""
        n = self.config.num_sps
        tau = ca.SX.sym("tau", 6 * n)
        plates = [*C1, *C2, *[ca.cross(a, b) for a, b in zip(C1, C2)], *P]
        body = []
        for i, part in enumerate(init_parts):
            body += [ca.vec(e) for e in part] + [tau[6 * i : 6 * i + 6]]
        W = [
            -(part[-1] @ tau[6 * i : 6 * i + 6]) for i, part in enumerate(init_parts)
        ]  # equilibrium
        return ca.Function(
            "literal_init", [drivers, tau], [ca.vertcat(*plates, *body, *W, ca.mmax(ca.fabs(tau)))]
        )

    @functools.lru_cache(maxsize=8)  # noqa: B019  # kept with the model, which lives on purpose
    def solver(self, max_iter: int) -> ca.Function:
        return symbolic.ipopt("opt_literal", self.nlp, max_iter)

    def gbounds(self, options: OptOptions) -> tuple[np.ndarray, np.ndarray]:
        """The paper's bounds as they stand: ``cosine_margin`` is a reduced-model setting,
        and so are locked legs."""
        if options.locks:
            raise ValueError("locked legs need the reduced formulation")
        return self._lbg, self._ubg

    def initial_x(self, plates: np.ndarray, forces: np.ndarray) -> np.ndarray:
        R = plates[:, :3, :3]
        drivers = np.concatenate(
            [R[:, :, 0].ravel(), R[:, :, 1].ravel(), plates[:, :3, 3].ravel()]
        )
        return np.asarray(self._init_fun(drivers, forces.ravel() / FORCE_SCALE)).ravel()

    def plates_of(self, x: np.ndarray) -> np.ndarray:
        """Plate poses from a solution: rotations projected onto SO(3) (polar), positions."""
        m = self.n_plates
        c1, c2, c3, p = (x[3 * m * k : 3 * m * (k + 1)].reshape(m, 3) for k in range(4))
        out = []
        for i in range(m):
            U, _, Vt = np.linalg.svd(np.column_stack([c1[i], c2[i], c3[i]]))
            out.append(make_transform(U @ Vt, p[i]))
        return np.array(out)

    def forces(self, x: np.ndarray) -> np.ndarray:
        """(N, 6) N, the leg-force variables of a solution."""
        return np.array([x[sl] for sl in self._tau_slices]) * FORCE_SCALE

    def params(self, T_goal: np.ndarray) -> np.ndarray:
        c = self.config
        return np.concatenate(
            [T_goal[:3, 0], T_goal[:3, 1], T_goal[:3, 3], [c.payload_mass], c.payload_point]
        )

    def bounds(self, options: OptOptions) -> tuple[np.ndarray, np.ndarray]:
        return force_bounds(self.config, int(self.x.numel()), options)

    def start(self, plates: np.ndarray, T_goal: np.ndarray):
        """(x0, parameters, x -> plates): every variable initialised from the plates, with
        base and end effector reset (the re-initialisation of 3.4.4)."""
        start = plates.copy()
        start[0], start[-1] = np.eye(4), T_goal
        return (
            self.initial_x(start, initial_forces(self.config, start)),
            self.params(T_goal),
            self.plates_of,
        )


@functools.lru_cache(maxsize=4)
def literal_model(config: AssemblerConfig) -> LiteralModel:
    return LiteralModel(config)
