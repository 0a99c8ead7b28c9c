"""Chain composition: plate poses in the base frame <-> per-SP relative poses.

``T_base_plate`` is (N + 1, 4, 4), plate 0 (the base) first and plate N (the end
effector) last. ``T_bottom_top`` is (N, 4, 4): entry i is the pose of plate i + 1
in the frame of plate i, i.e. SP i's top plate in its own (bottom-plate) frame.
"""

from __future__ import annotations

import numpy as np

from assembler_ros.core.transforms import inverse, taa_to_transform, transform_to_taa


def compose(T_bottom_top: np.ndarray, T_base_plate0: np.ndarray | None = None) -> np.ndarray:
    """Plate poses: T_base_plate[i+1] = T_base_plate[i] @ T_bottom_top[i].

    Args:
        T_bottom_top: (N, 4, 4) per-SP relative poses.
        T_base_plate0: (4, 4) pose of plate 0; identity by default (M6).
    Returns:
        (N + 1, 4, 4) plate poses in the base frame.
    """
    n = len(T_bottom_top)
    out = np.empty((n + 1, 4, 4))
    out[0] = np.eye(4) if T_base_plate0 is None else T_base_plate0
    for i in range(n):
        out[i + 1] = out[i] @ T_bottom_top[i]
    return out


def decompose(T_base_plate: np.ndarray) -> np.ndarray:
    """Per-SP relative poses (N, 4, 4): T_bottom_top[i] = T_base_plate[i]^-1 T_base_plate[i+1]."""
    return np.array([inverse(a) @ b for a, b in zip(T_base_plate[:-1], T_base_plate[1:])])


def plates_from_taa(taa: np.ndarray) -> np.ndarray:
    """(K, 4, 4) transforms from (K, 6) TAA rows [m, rad]."""
    return np.array([taa_to_transform(row) for row in np.asarray(taa, dtype=float)])


def plates_to_taa(T: np.ndarray) -> np.ndarray:
    """(K, 6) TAA rows [m, rad] of (K, 4, 4) transforms."""
    return np.array([transform_to_taa(t) for t in T])
