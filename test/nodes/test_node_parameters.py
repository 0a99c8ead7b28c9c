"""Each node's parameter table against its parameter file and its msg_docs page, and the
descriptors the table gives rclpy (assembler_ros.nodes.parameters). No ROS graph: the
nodes' own tests declare the tables on live nodes.

A parameter is spelled in its node's table; ``config/<node>.yaml`` and the parameter table
of ``msg_docs/<page>.md`` repeat it for users, and these tests hold the three together:
every name, type, default, unit and restart-only mark.
"""

import math
import re
from pathlib import Path

import pytest
import yaml

from assembler_ros.core.parameters import Param, integer, number
from assembler_ros.nodes import leg_driver, planner, sim, state
from assembler_ros.nodes.parameters import (
    ASSEMBLER_CONFIG,
    ValidatedParameters,
    declared_descriptor,
    described,
)

ROOT = Path(__file__).resolve().parents[2]
#: node name -> (its parameters as declared, its parameter file or None, its msg_docs page)
NODES = {
    "planner": (ValidatedParameters.declared(planner.PARAMETERS), "planner.yaml", "planner.md"),
    "state": (ValidatedParameters.declared(state.PARAMETERS), "state.yaml", "state.md"),
    "leg_driver": (leg_driver.PARAMETERS, "leg_driver.yaml", "leg_driver.md"),
    "assembler_sim": (sim.PARAMETERS, None, "simulator.md"),
}
DOC_HEADER = "| parameter | type | default | unit | rule, meaning |"
RESTART = "*restart*"  # how a page marks a restart-only (read_only) parameter


def flatten(tree: dict, prefix: str = "") -> dict:
    """Nested parameter-file keys as ROS names them (``payload: mass:`` is ``payload.mass``)."""
    out = {}
    for k, v in tree.items():
        out.update(flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def comments(text: str) -> dict[str, str]:
    """Dotted key -> the comment on its line, for a parameter file of one key per line."""
    path: list[tuple[int, str]] = []
    out = {}
    for line in text.splitlines():
        m = re.match(r"^( *)([\w.]+):([^#]*)(?:#(.*))?$", line)
        if not m:
            continue
        indent = len(m[1])
        while path and path[-1][0] >= indent:
            path.pop()
        path.append((indent, m[2]))
        out[".".join(k for _, k in path)] = (m[4] or "").strip()
    return out


def doc_rows(page: str) -> list[list[str]]:
    """The cells of each row of the page's parameter table (``\\|`` is a pipe in a cell)."""
    lines = (ROOT / "msg_docs" / page).read_text().splitlines()
    assert lines.count(DOC_HEADER) == 1, f"{page}: one table headed {DOC_HEADER!r}"
    rows = []
    for line in lines[lines.index(DOC_HEADER) + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]])
    return rows


def close(shown, value, text: str) -> bool:
    """``shown`` (parsed from ``text``) is ``value``, a float to the digits shown."""
    if isinstance(value, bool) or isinstance(value, str):
        return shown == value and type(shown) is type(value)
    if isinstance(value, list):
        return (
            isinstance(shown, list)
            and len(shown) == len(value)
            and all(close(s, v, str(s)) for s, v in zip(shown, value))
        )
    if isinstance(value, int):
        return shown == value and type(shown) is int
    decimals = len(text.split(".")[1]) if "." in text else 0
    return isinstance(shown, (int, float)) and abs(shown - value) <= 0.5 * 10.0**-decimals


def documented(cell: str, p: Param, default) -> bool:
    """A docs default cell agrees with the entry: ``unset...`` for a list declared without
    a value, ``the description's (v)`` for one taken from the robot description, a string
    (in backticks or not; ``""`` the empty one), else the value; a ``(note)`` after it is
    ignored."""
    if p.default is None:
        return cell.startswith("unset")
    if callable(p.default):
        m = re.fullmatch(r"the description's \((.+)\)", cell)
        return bool(m) and close(yaml.safe_load(m[1]), default, m[1])
    text = re.sub(r" \(.*\)$", "", cell)
    if isinstance(default, str):
        return text.strip("`") == (default or '""')
    return close(yaml.safe_load(text), default, text)


@pytest.mark.parametrize("node", [n for n, (_, file, _) in NODES.items() if file])
def test_the_parameter_file_sets_every_parameter_to_its_default_and_names_its_unit(node, config):
    table, file, _ = NODES[node]
    text = (ROOT / "config" / file).read_text()
    values = flatten(yaml.safe_load(text)[node]["ros__parameters"])
    assert list(values) == list(table.names), f"config/{file} vs the {node} table"
    for p in table:
        default = p.default_for(config)
        assert values[p.name] == default and type(values[p.name]) is type(default), (
            p.name,
            values[p.name],
        )
    notes = {k.removeprefix(f"{node}.ros__parameters."): c for k, c in comments(text).items()}
    for p in table:
        if p.unit != "-":
            assert re.match(rf"{re.escape(p.unit)}(?![\w/^])", notes[p.name]), (
                f"config/{file}: the comment on {p.name} should start with {p.unit}: "
                f"{notes[p.name]!r}"
            )


@pytest.mark.parametrize("node", NODES)
def test_the_docs_table_lists_every_parameter_with_its_type_default_unit_and_restart(node, config):
    table, _, page = NODES[node]
    rows = doc_rows(page)
    names = [re.fullmatch(r"`([\w.]+)`", r[0])[1] for r in rows]
    assert names == list(table.names), f"msg_docs/{page} vs the {node} table"
    for (_, type_, default, unit, rule), p in zip(rows, table):
        assert (type_, unit) == (p.type, p.unit), (p.name, type_, unit)
        assert documented(default, p, p.default_for(config)), (
            p.name,
            default,
            p.default_for(config),
        )
        assert (RESTART in rule) == p.read_only, (p.name, rule)


def test_every_node_reads_the_robot_description_from_the_same_entry():
    tables = [table for table, _, _ in NODES.values()]
    assert all(t["assembler_config"] is ASSEMBLER_CONFIG for t in tables)


# --- descriptors -------------------------------------------------------------------------


def test_the_declared_descriptor_holds_description_unit_and_rules_as_text():
    p = Param(
        "t",
        "double",
        1.0,
        "s",
        "a timeout",
        (number("> 0", above=0), number("at most 10 s", high=10)),
        read_only=True,
    )
    d = declared_descriptor(p)
    assert d.description == "a timeout [s]" and d.additional_constraints == "> 0; at most 10 s"
    # rclpy enforces these ahead of the node's own rules, with its own reasons: not declared
    assert not d.read_only and not d.floating_point_range and not d.integer_range
    assert declared_descriptor(Param("k", "int", 1, "-", "a count")).description == "a count"


def test_described_adds_read_only_and_the_range_of_the_type():
    d = described(
        declared_descriptor(Param("t", "double", 1.0, "s", "", number("", above=0, high=math.pi))),
        Param("t", "double", 1.0, "s", "", number("", above=0, high=math.pi), read_only=True),
    )
    assert d.read_only and not d.integer_range
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (
        0.0,
        math.pi,
    )
    n = Param("n", "int", 3, "-", "", integer("", 2, 10))
    d = described(declared_descriptor(n), n)
    assert not d.read_only and not d.floating_point_range
    assert (
        d.integer_range[0].from_value,
        d.integer_range[0].to_value,
        d.integer_range[0].step,
    ) == (2, 10, 1)
    plain = Param("s", "string", "", "-", "")
    assert not described(declared_descriptor(plain), plain).floating_point_range


def test_every_table_entry_makes_a_descriptor():
    for table, _, _ in NODES.values():
        for p in table:
            d = described(declared_descriptor(p), p)
            assert d.description.startswith(p.description) and d.read_only == p.read_only
            assert bool(d.floating_point_range or d.integer_range) == (p.range is not None)
