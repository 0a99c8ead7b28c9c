"""Same-SP initialiser (Section 3.3.2, eq. 21): every SP takes one shared pose.

With every SP at (R, p): R_i = R^i and p_i = (sum_{l<i} R^l) p, so the goal fixes
r = r_goal / N and p by one linear solve of p_goal = (sum_{l<N} R^l) p. The first try
is rejected when p is more than 60 deg from vertical (p_z <= |p| cos 60 deg); the
second try reflects the goal rotation about pi, r' = r (|r| - 2 pi) / |r|.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from assembler_ros.core.chain import compose
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.transforms import make_transform, rotvec_to_matrix

MAX_TILT = math.pi / 3  # rad: the shared SP translation must be within 60 deg of vertical

#: The demo's bent-over goal (TAA, m and rad): end effector facing down beside the base. It is
#: the same-SP stack of four 45 deg tilts about x, so this initialiser reaches it exactly.
BENT_OVER_GOAL = (0.2104, -1.1687, 0.4985, math.pi, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class SameSPResult:
    """T_base_plate: (N + 1, 4, 4) the initial stack.

    reflected: the second (reflected) try was used. accepted: the shared translation
    passed the 60 deg test; when neither try passes, the try closer to vertical is
    returned with accepted False.
    """

    T_base_plate: np.ndarray
    reflected: bool
    accepted: bool


def normalise_rotation(r: np.ndarray) -> np.ndarray:
    """Bring |r| into [0, 2 pi): r <- r (|r| - 2 k pi) / |r| for |r| in [2 k pi, 2 (k+1) pi)."""
    theta = float(np.linalg.norm(r))
    k = math.floor(theta / (2 * math.pi))
    return r if k == 0 else r * (theta - 2 * k * math.pi) / theta


def shared_pose(n: int, p_goal: np.ndarray, r_goal: np.ndarray) -> np.ndarray:
    """(4, 4) the shared SP pose (R, p) of eq. 21 for N = n SPs."""
    R = rotvec_to_matrix(r_goal / n)
    S = sum(np.linalg.matrix_power(R, k) for k in range(n))
    return make_transform(R, np.linalg.solve(S, p_goal))


def _tilt_cosine(T: np.ndarray) -> float:
    p = T[:3, 3]
    return float(p[2] / max(np.linalg.norm(p), 1e-300))


def same_sp_tries(config: AssemblerConfig, goal_taa: np.ndarray) -> list[SameSPResult]:
    """Both same-SP stacks for a goal: the first try, then (for a rotated goal) the reflected one.

    Args:
        goal_taa: (6,) goal of plate N in the base frame, TAA [m, rad]. Its rotation
            vector is used as given (|r| may exceed pi: the reflection depends on it).
    """
    goal_taa = np.asarray(goal_taa, dtype=float)
    n = config.num_sps
    r = normalise_rotation(goal_taa[3:])
    theta = float(np.linalg.norm(r))
    rotations = [(False, r)] + ([(True, r * (theta - 2 * math.pi) / theta)] if theta > 0 else [])
    out = []
    for reflected, rot in rotations:
        T = shared_pose(n, goal_taa[:3], rot)
        out.append(
            SameSPResult(
                compose(np.repeat(T[None], n, axis=0)),
                reflected,
                _tilt_cosine(T) > math.cos(MAX_TILT),
            )
        )
    return out


def same_sp_init(config: AssemblerConfig, goal_taa: np.ndarray) -> SameSPResult:
    """The same-SP initial stack: the first accepted try, else the try closer to vertical."""
    tries = same_sp_tries(config, goal_taa)
    for t in tries:
        if t.accepted:
            return t
    return max(tries, key=lambda t: _tilt_cosine(t.T_base_plate[1]))
