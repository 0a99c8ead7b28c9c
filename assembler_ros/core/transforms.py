"""Rotations and homogeneous transforms.

TAA (translation-axis-angle, the paper's eq. 2) is a 6-vector ``[x, y, z, rx, ry, rz]``:
position in m and a rotation vector ``r = theta * axis`` in rad. A transform ``T_a_b``
is the (4, 4) pose of frame b in frame a (eq. 4).
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-8  # rad: below this, Rodrigues uses its Taylor series


def skew(v: np.ndarray) -> np.ndarray:
    """[v], the (..., 3, 3) cross-product matrices of (..., 3) vectors:
    ``skew(v) @ u == cross(v, u)``."""
    v = np.asarray(v, dtype=float)
    K = np.zeros(v.shape + (3,))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return K


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis of (..., 3) arrays (broadcast). Same as np.cross, which
    spends most of its time on axis bookkeeping for the small arrays used here."""
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1], axis=-1)


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` on the antisymmetric part of a (3, 3) matrix."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def rotvec_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues (eq. 3): R = I + sin|r| [r]/|r| + (1 - cos|r|) [r]^2/|r|^2.

    Args:
        r: (..., 3) rotation vectors, rad.
    Returns:
        (..., 3, 3) rotation matrices. Series coefficients are used for |r| < 1e-8.
    """
    r = np.asarray(r, dtype=float)
    theta2 = np.einsum("...i,...i->...", r, r)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)  # no 0 / 0 in the branch np.where discards
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    K = skew(r)
    return np.eye(3) + a * K + b * (K @ K)


def cayley(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation from a (3,) Gibbs vector w = tan(angle / 2) * axis (Cayley transform):

        R = I + 2 ([w] + [w]^2) / (1 + w . w)

    The numpy twin of :func:`symbolic.cayley`, which the optimisers' rotations use.
    """
    K = skew(w)
    return np.eye(3) + 2 * (K + K @ K) / (1 + w @ w)


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Log map: the rotation vector of R with angle in [0, pi].

    Robust near 0 (series) and near pi (axis from the symmetric part, sign from the
    antisymmetric part); at exactly pi either of the two equal answers is returned.
    """
    R = np.asarray(R, dtype=float)
    v = vee(R)  # = sin(theta) * axis
    s = float(np.linalg.norm(v))
    c = 0.5 * (np.trace(R) - 1.0)
    theta = float(np.arctan2(s, c))
    if theta < _SMALL:
        return v * (1.0 + theta**2 / 6.0)
    if c > 0.0:
        return v * (theta / s)
    # Near pi: S = cos(theta) I + (1 - cos(theta)) a a^T.
    aa = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(aa)))
    axis = aa[:, k] / np.sqrt(aa[k, k])
    if axis @ v < 0.0:
        axis = -axis
    return theta * axis


def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(4, 4) T = [[R, p], [0, 1]] from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def taa_to_transform(taa: np.ndarray) -> np.ndarray:
    """(4, 4) transform from a (6,) TAA vector [m, rad]."""
    taa = np.asarray(taa, dtype=float)
    if taa.shape != (6,):
        raise ValueError(f"a TAA pose has 6 numbers, got shape {taa.shape}")
    return make_transform(rotvec_to_matrix(taa[3:]), taa[:3])


def transform_to_taa(T: np.ndarray) -> np.ndarray:
    """(6,) TAA vector [m, rad] of a (4, 4) transform (angle in [0, pi])."""
    return np.concatenate([T[:3, 3], matrix_to_rotvec(T[:3, :3])])


def inverse(T: np.ndarray) -> np.ndarray:
    """T^-1 = [[R^T, -R^T p], [0, 1]]."""
    R, p = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ p)


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """T <> p (eq. 5) for (..., 3) points: R p + t."""
    return points @ T[:3, :3].T + T[:3, 3]


def rotation_angle(R: np.ndarray) -> float:
    """Angle in [0, pi] rad of a rotation matrix."""
    return float(np.linalg.norm(matrix_to_rotvec(R)))
