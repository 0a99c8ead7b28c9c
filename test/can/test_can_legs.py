"""Leg indexing and joint names (assembler_ros.can.legs)."""

import pytest

from assembler_ros.can.legs import LEG_NAMES, NUM_LEGS, leg_index, leg_name, names_of


def test_names_are_sp_major_and_zero_based():
    assert NUM_LEGS == 24
    assert LEG_NAMES[:7] == (
        "sp0_leg0",
        "sp0_leg1",
        "sp0_leg2",
        "sp0_leg3",
        "sp0_leg4",
        "sp0_leg5",
        "sp1_leg0",
    )
    assert LEG_NAMES[-1] == "sp3_leg5"
    assert [leg_index(n) for n in LEG_NAMES] == list(range(24))
    assert leg_name(13) == "sp2_leg1"


def test_bad_names_and_indices_are_named():
    with pytest.raises(KeyError, match="'sp4_leg0'"):
        leg_index("sp4_leg0")
    with pytest.raises(IndexError, match="24"):
        leg_name(24)
    assert names_of([0, 23]) == "sp0_leg0, sp3_leg5"
