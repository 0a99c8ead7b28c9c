"""Joint naming and leg indexing, one convention for the whole package.

A leg is addressed by a flat index ``k = 6 * sp + leg``: SP 0 (at the base) first, legs in
joint-table order. That is the order of every (N, 6) leg array flattened row by row and of
every (6N,) leg array. Its joint name (one prismatic joint per leg) is ``sp<sp>_leg<leg>``,
both 0-based: ``sp0_leg0`` .. ``sp<N-1>_leg5``.
"""

from __future__ import annotations

import functools

LEGS_PER_SP = 6


def joint_names(num_sps: int) -> list[str]:
    """["sp0_leg0", ..., "sp<N-1>_leg5"], in flat leg order."""
    return [f"sp{i}_leg{j}" for i in range(num_sps) for j in range(LEGS_PER_SP)]


def joint_name(k: int, num_sps: int) -> str:
    """Joint name of flat leg index ``k``; IndexError outside 0..6N-1."""
    if not 0 <= k < LEGS_PER_SP * num_sps:
        raise IndexError(f"leg index {k} outside 0..{LEGS_PER_SP * num_sps - 1}")
    return f"sp{k // LEGS_PER_SP}_leg{k % LEGS_PER_SP}"


@functools.lru_cache(maxsize=None)
def _indices(num_sps: int) -> dict[str, int]:
    return {name: k for k, name in enumerate(joint_names(num_sps))}


def joint_index(name: str, num_sps: int) -> int:
    """Flat leg index of a joint name; KeyError naming the bad name."""
    try:
        return _indices(num_sps)[name]
    except KeyError:
        raise KeyError(
            f"unknown joint {name!r}: expected sp<0..{num_sps - 1}>_leg<0..{LEGS_PER_SP - 1}>"
        ) from None
