"""The 24 legs of the CAN protocol, in the package's naming (core/joints.py).

Flat leg index ``k = 6 * sp + leg`` (0..23) is the order of every (24,) array of the driver
and simulator and of the frames in ``config/assembler_can.dbc``; joint names run
``sp0_leg0`` .. ``sp3_leg5``.
"""

from __future__ import annotations

from assembler_ros.core.joints import LEGS_PER_SP, joint_index, joint_name, joint_names

NUM_SPS = 4  # the protocol's frame layout carries exactly 4 SPs
NUM_LEGS = NUM_SPS * LEGS_PER_SP

LEG_NAMES: tuple[str, ...] = tuple(joint_names(NUM_SPS))


def leg_name(k: int) -> str:
    """Joint name of flat leg index ``k``; IndexError outside 0..23."""
    return joint_name(k, NUM_SPS)


def leg_index(name: str) -> int:
    """Flat index of a joint name; KeyError naming the bad name."""
    return joint_index(name, NUM_SPS)


def names_of(indices) -> str:
    """``"sp0_leg1, sp2_leg3"``: joint names of flat indices, for messages."""
    return ", ".join(leg_name(int(k)) for k in indices)
