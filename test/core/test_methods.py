"""The user-facing names (assembler_ros.core.methods): str enums that equal their strings."""

import numpy as np
import pytest

from assembler_ros.cli import _parser
from assembler_ros.core.methods import Formulation, Initialiser, Method, values
from assembler_ros.core.planner import METHODS, PlanSettings, plan


def test_members_equal_and_hash_as_their_strings():
    for kind in (Method, Formulation, Initialiser):
        for member in kind:
            assert member == member.value and {member.value: 1}[member] == 1
            assert kind(member.value) is member
    assert values(Method) == METHODS == ("naive", "trust", "auto")


def test_the_cli_offers_exactly_the_enums_choices():
    sub = _parser()._subparsers._group_actions[0].choices
    choices = {
        name: {a.dest: a.choices for a in p._actions if a.choices} for name, p in sub.items()
    }
    assert tuple(choices["trajectory"]["method"]) == values(Method)
    assert tuple(choices["pose"]["formulation"]) == values(Formulation)
    assert tuple(choices["pose"]["init"]) == values(Initialiser)
    assert tuple(choices["init"]["method"]) == values(Initialiser)


def test_an_unknown_method_is_refused_by_name(config):
    with pytest.raises(
        ValueError, match=r"method must be one of \('naive', 'trust', 'auto'\), got 'fast'"
    ):
        plan(config, np.zeros(6), config.rest_plates(), PlanSettings(method="fast"))
