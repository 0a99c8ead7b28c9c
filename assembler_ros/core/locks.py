"""Locked legs: failed self-locking actuators, each a rigid strut of known length.

A lock set holds flat leg indices (:mod:`joints`) with their held lengths (m). OPT and the
trajectory planners keep every locked leg at exactly its length: the optimisers as an
equality on the leg's squared-length row (lb = ub = L^2, :meth:`symbolic.Rows.bounds`),
and every pose and waypoint is re-checked here with the numpy core to ``LOCK_TOL``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.joints import LEGS_PER_SP, joint_index, joint_name
from assembler_ros.core.kinematics import VALIDITY_TOL, chain_leg_lengths

LOCK_TOL = 1e-6  # m: a locked leg's length in every pose and waypoint, to this


@dataclasses.dataclass(frozen=True)
class LegLocks:
    """held: (flat leg index, length m) pairs, by index; empty: nothing locked."""

    held: tuple[tuple[int, float], ...] = ()

    @classmethod
    def of(cls, config: AssemblerConfig, lengths: Mapping[str, float]) -> "LegLocks":
        """Locks from joint names (``sp<i>_leg<j>``) to lengths (m); ValueError naming the
        first unknown name, non-finite length, or length outside that leg's stroke."""
        held = []
        for name, length in lengths.items():
            try:
                k = joint_index(name, config.num_sps)
            except KeyError as e:
                raise ValueError(e.args[0]) from None
            sp = config.sp(k // LEGS_PER_SP)
            if not isinstance(length, (int, float)) or not math.isfinite(length):
                raise ValueError(
                    f"lock {name}: length must be a finite number (m), got {length!r}"
                )
            if not sp.length_min - VALIDITY_TOL <= length <= sp.length_max + VALIDITY_TOL:
                raise ValueError(
                    f"lock {name}={length:g} m: outside the stroke "
                    f"[{sp.length_min:g}, {sp.length_max:g}] m"
                )
            held.append((k, float(length)))
        return cls(tuple(sorted(held)))

    def __bool__(self) -> bool:
        return bool(self.held)

    def names(self, num_sps: int) -> dict[str, float]:
        """joint name -> held length (m)."""
        return {joint_name(k, num_sps): length for k, length in self.held}

    def describe(self, num_sps: int) -> str:
        """'sp1_leg3=0.4712 m, ...', or 'none'."""
        return ", ".join(f"{n}={v:.4f} m" for n, v in self.names(num_sps).items()) or "none"

    def broken(self, num_sps: int, leg_lengths: np.ndarray, tol: float = LOCK_TOL) -> list[str]:
        """Locked legs whose length in ``leg_lengths`` ((N, 6) m) is off by more than
        ``tol``: 'sp1_leg3 at 0.4690 m, held 0.4712 m' each."""
        flat = np.asarray(leg_lengths, dtype=float).ravel()
        return [
            f"{joint_name(k, num_sps)} at {flat[k]:.4f} m, held {length:.4f} m"
            for k, length in self.held
            if not abs(flat[k] - length) <= tol
        ]


def onto_locks(
    config: AssemblerConfig, T_base_plate: np.ndarray, locks: LegLocks, tolerance: float
) -> np.ndarray:
    """A measured stack moved onto its locks: every SP with a locked leg re-solved by FK
    from its measured leg lengths, the locked ones replaced by their held lengths, so a
    plan can start from it exactly. ValueError naming a locked leg measured further than
    ``tolerance`` (m) from its held length, or an SP whose FK fails.

    Args:
        T_base_plate: (N + 1, 4, 4) plate poses, base frame (e.g. the state node's).
    """
    n = config.num_sps
    lengths = chain_leg_lengths(config, T_base_plate)
    far = locks.broken(n, lengths, tolerance)
    if far:
        raise ValueError(
            f"locked legs off their held lengths by more than {tolerance:g} m: " + "; ".join(far)
        )
    if not locks.broken(n, lengths):
        return np.array(T_base_plate, dtype=float)
    target = lengths.copy()
    for k, length in locks.held:
        target.flat[k] = length
    rel = decompose(T_base_plate)
    for i, fk in enumerate(chain_forward_kinematics(config.sps, target, rel)):
        if not fk.ok:
            raise ValueError(
                f"SP {i}: no pose with its locked legs at their held lengths ({fk.status.value})"
            )
        rel[i] = fk.T_bottom_top
    return compose(rel)
