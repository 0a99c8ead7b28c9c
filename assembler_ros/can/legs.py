"""Leg indexing and joint names shared by the CAN protocol, the driver and the nodes.

A leg is addressed by a flat index ``k = 6 * sp + leg`` (0..23), SP 0 (at the base) first
and legs in joint-table order, the order of every (24,) array in this package and of the
frames in ``config/assembler_can.dbc``. Its ROS joint name is ``sp<sp>_leg<leg>``, both
0-based: ``sp0_leg0`` .. ``sp3_leg5``.
"""

from __future__ import annotations

NUM_SPS = 4  # the protocol's frame layout carries exactly 4 SPs
LEGS_PER_SP = 6
NUM_LEGS = NUM_SPS * LEGS_PER_SP

LEG_NAMES: tuple[str, ...] = tuple(f"sp{k // LEGS_PER_SP}_leg{k % LEGS_PER_SP}" for k in range(NUM_LEGS))
_INDEX = {name: k for k, name in enumerate(LEG_NAMES)}


def leg_name(k: int) -> str:
    """Joint name of flat leg index ``k``; IndexError outside 0..23."""
    if not 0 <= k < NUM_LEGS:
        raise IndexError(f"leg index {k} outside 0..{NUM_LEGS - 1}")
    return LEG_NAMES[k]


def leg_index(name: str) -> int:
    """Flat index of a joint name; KeyError naming the bad name."""
    try:
        return _INDEX[name]
    except KeyError:
        raise KeyError(f"unknown joint {name!r}: expected sp<0..3>_leg<0..5>") from None


def names_of(indices) -> str:
    """``"sp0_leg1, sp2_leg3"``: joint names of flat indices, for messages."""
    return ", ".join(leg_name(int(k)) for k in indices)
