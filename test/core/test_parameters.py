"""Parameter tables as plain data (assembler_ros.core.parameters)."""

import math

import pytest

from assembler_ros.core.config import ConfigError
from assembler_ros.core.parameters import Param, Rule, Table, integer, number, one_of

POSITIVE = number("must be a finite number > 0", above=0)


def test_rules_refuse_with_the_name_the_rule_and_the_value():
    assert POSITIVE.reason("x", 1) is None
    assert POSITIVE.reason("x", 0.0) == "x: must be a finite number > 0, got 0.0"
    assert POSITIVE.reason("x", True) == "x: must be a finite number > 0, got True"
    assert POSITIVE.reason("x", math.nan) is not None
    assert number("in [0, 1]", low=0, high=1).reason("x", 0) is None
    assert number("in [0, 1]", low=0, high=1).reason("x", 1.5) == "x: in [0, 1], got 1.5"
    assert (
        integer("an integer in [2, 4]", 2, 4).reason("n", 2.0)
        == "n: an integer in [2, 4], got 2.0"
    )
    assert integer("an integer in [2, 4]", 2, 4).reason("n", 4) is None
    assert one_of(["a", "b"]).reason("m", "c") == "m: must be one of a, b, got 'c'"
    assert one_of(["a", "b"]).reason("m", None) == "m: must be one of a, b, got None"
    odd = number("must lie in [0, 1]", low=0, high=1, form="{name} {text}, got {value!r}")
    assert odd.reason("rate", 2.0) == "rate must lie in [0, 1], got 2.0"


def test_an_entry_checks_its_rules_in_order_and_shares_their_range():
    p = Param("t", "double", 1.0, "s", "a timeout", (POSITIVE, number("at most 10 s", high=10)))
    assert p.reason(-1.0) == "t: must be a finite number > 0, got -1.0"
    assert p.reason(60.0) == "t: at most 10 s, got 60.0"
    assert p.reason(10) is None
    assert p.range == (0, 10)
    assert p.constraints == "must be a finite number > 0; at most 10 s"
    assert Param("u", "double", 1.0, "s", "", POSITIVE).range is None  # one-sided: no range
    one = Param("v", "int", 3, "-", "", integer("in [2, 4]", 2, 4))  # one rule: no tuple needed
    assert one.checks == (one.rules,) and one.reason(5) == "v: in [2, 4], got 5"
    assert one.range == (2, 4)


def test_defaults_must_be_of_the_declared_type():
    """rclpy fixes a parameter's type from its default: an int default makes a double an int."""
    with pytest.raises(ValueError, match="x: default 1 is not a double"):
        Param("x", "double", 1, "m", "")
    with pytest.raises(ValueError, match="is not a int"):
        Param("n", "int", True, "-", "")
    with pytest.raises(ValueError, match="is not a string"):
        Param("s", "string", None, "-", "")
    Param("legs", "int[]", None, "-", "")  # a list may be declared unset
    Param("offsets", "double[3]", [0.0, 0.0, 0.0], "N", "")
    with pytest.raises(ValueError):
        Param("offsets", "double[3]", [0, 0, 0], "N", "")
    robot = Param("mass", "double", lambda robot: robot.payload_mass, "kg", "")
    assert robot.default_for(type("Robot", (), {"payload_mass": 5.0})) == 5.0


def test_a_table_checks_the_values_given_and_knows_its_restart_only_entries():
    table = Table(
        Param("a", "double", 1.0, "m", "", POSITIVE, read_only=True),
        Param("b", "double", 2.0, "m", "", POSITIVE),
    ) + Table(Param("c", "bool", False, "-", ""))
    assert (
        table.names == ("a", "b", "c")
        and len(table) == 3
        and "b" in table
        and table["c"].type == "bool"
    )
    assert table.defaults() == {"a": 1.0, "b": 2.0, "c": False}
    table.check({"b": 3.0})  # "a" absent: not checked
    with pytest.raises(ConfigError, match=r"^a: must be a finite number > 0, got -1.0$"):
        table.check({"b": -2.0, "a": -1.0})  # the first in table order
    assert table.restart_only(["c", "a", "elsewhere"]) == ["a"]
    with pytest.raises(ValueError, match="declared twice"):
        table + Table(Param("a", "double", 1.0, "m", ""))


def test_a_rule_is_plain_data():
    rule = Rule("must be even", lambda v: v % 2 == 0)
    assert (
        rule.low is None and rule.high is None and rule.reason("k", 3) == "k: must be even, got 3"
    )
