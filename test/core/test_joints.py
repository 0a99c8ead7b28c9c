"""Joint naming and leg indexing (assembler_ros.core.joints)."""

import pytest

from assembler_ros.core.joints import LEGS_PER_SP, joint_index, joint_name, joint_names

SP_COUNTS = (1, 2, 4, 7)


@pytest.mark.parametrize("num_sps", SP_COUNTS)
def test_names_and_indices_are_inverse_in_flat_leg_order(num_sps):
    names = joint_names(num_sps)
    assert len(names) == len(set(names)) == LEGS_PER_SP * num_sps
    for k, name in enumerate(names):
        assert joint_name(k, num_sps) == name
        assert joint_index(name, num_sps) == k
    assert names[:LEGS_PER_SP] == [
        f"sp0_leg{j}" for j in range(LEGS_PER_SP)
    ]  # SP 0 first, row by row
    assert names[-1] == f"sp{num_sps - 1}_leg{LEGS_PER_SP - 1}"


def test_out_of_range_indices_and_unknown_names_are_named():
    with pytest.raises(IndexError, match=r"leg index 24 outside 0\.\.23"):
        joint_name(24, 4)
    with pytest.raises(IndexError, match=r"leg index -1 outside 0\.\.23"):
        joint_name(-1, 4)
    for bad in ("sp4_leg0", "sp0_leg6", "sp00_leg1", "leg1", ""):
        with pytest.raises(
            KeyError, match=rf"unknown joint '{bad}': expected sp<0\.\.3>_leg<0\.\.5>"
        ):
            joint_index(bad, 4)
