"""Force-free least-squares forward kinematics, the naive planner's fallback (N1, Section 4.1).

For one SP: the valid top-plate pose whose leg lengths are nearest the targets,

    min sum_j (|L_j| - l_j)^2   subject to every validity constraint of the SP,

solved by IPOPT from a warm start (the Assembler's FK decomposes into per-SP problems).
The pose is parameterised as in OPT: a position and a Gibbs vector relative to the
warm start's rotation.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from assembler_ros.core import symbolic
from assembler_ros.core._casadi import ca
from assembler_ros.core.config import SPGeometry
from assembler_ros.core.kinematics import leg_lengths
from assembler_ros.core.transforms import cayley, make_transform

N1_TOL = 1e-9  # m: a least-squares answer this close to the targets reproduces them
FK_TOL = 1e-14  # IPOPT KKT tolerance: a least-squares fit solved to the last digit
MAX_ITERATIONS = 200  # IPOPT iterations of one fit before it reports failure


@dataclasses.dataclass(frozen=True)
class N1Result:
    """T_bottom_top: (4, 4) the valid pose found; residual: m, max |length - target|;
    ok: IPOPT converged (the pose is valid; its lengths may differ from the targets)."""

    T_bottom_top: np.ndarray
    residual: float
    ok: bool


class N1Model:
    """The N1 problem of one SP geometry, built once."""

    def __init__(self, sp: SPGeometry):
        x = ca.SX.sym("x", 6)  # p (3), Gibbs vector (3)
        anchor = ca.SX.sym("anchor", 3, 3)
        target = ca.SX.sym("target", 6)
        bottom = (ca.SX.eye(3), ca.SX.zeros(3, 1))
        top = (anchor @ symbolic.cayley(x[3:]), x[:3])
        cons = symbolic.sp_constraints(sp, bottom, top)
        _, L = symbolic.sp_legs(sp, bottom, top)
        length = ca.sqrt(ca.sum2(L * L))
        g = ca.vertcat(*cons.values())
        nlp = {
            "x": x,
            "p": ca.vertcat(ca.vec(anchor), target),
            "f": ca.sumsqr(length - target),
            "g": g,
        }
        self.solver = symbolic.ipopt("fk_n1", nlp, MAX_ITERATIONS, tol=FK_TOL)
        self.ng = int(g.numel())

    def solve(self, sp: SPGeometry, lengths: np.ndarray, T_start: np.ndarray) -> N1Result:
        anchor = T_start[:3, :3]
        sol = self.solver(
            x0=np.concatenate([T_start[:3, 3], np.zeros(3)]),
            p=np.concatenate([anchor.ravel(order="F"), lengths]),
            lbg=np.zeros(self.ng),
            ubg=np.full(self.ng, np.inf),
        )
        x = np.asarray(sol["x"]).ravel()
        T = make_transform(anchor @ cayley(x[3:]), x[:3])
        ok = self.solver.stats()["success"] and bool(np.all(np.isfinite(x)))
        return N1Result(T, float(np.max(np.abs(leg_lengths(sp, T) - lengths))), ok)


@functools.lru_cache(maxsize=8)
def n1_model(sp: SPGeometry) -> N1Model:
    return N1Model(sp)


def least_squares_fk(sp: SPGeometry, lengths: np.ndarray, T_start: np.ndarray) -> N1Result:
    """N1 for one SP: the valid pose nearest the target lengths (6,) m, warm-started at T_start."""
    return n1_model(sp).solve(sp, np.asarray(lengths, dtype=float), T_start)
