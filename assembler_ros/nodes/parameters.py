"""A node's parameter table (core.parameters) on rclpy: declared with descriptors, the
parameters the planner and the state node share, and :class:`ValidatedParameters`."""

from __future__ import annotations

import copy
from typing import Any, Callable, Generic, TypeVar

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import AssemblerConfig, load_config
from assembler_ros.core.parameters import Param, Rule, Table, number, one_of

#: The robot description every node loads at start.
ASSEMBLER_CONFIG = Param(
    "assembler_config",
    "string",
    "",
    "-",
    'robot description file; "" = the packaged config/assembler.yaml',
    read_only=True,
)
#: payload.source: the configured payload, or the one the state node identified.
PAYLOAD_SOURCES = ("configured", "measured")
#: The payload the planner and the state node compute with, the description's by default.
PAYLOAD_PARAMETERS = Table(
    Param(
        "payload.mass",
        "double",
        lambda robot: robot.payload_mass,
        "kg",
        "payload at the end effector (overrides assembler.payload.mass)",
        number("must be a finite number >= 0 (kg)", low=0),
    ),
    Param(
        "payload.point",
        "double[3]",
        lambda robot: robot.payload_point.tolist(),
        "m",
        "where the payload acts, end-effector frame (overrides assembler.payload.point)",
        Rule(
            "expected 3 finite numbers (m, end-effector frame)",
            lambda v: finite_array(v, (3,)) is not None,
        ),
    ),
    Param(
        "payload.source",
        "string",
        "configured",
        "-",
        "configured: plan and predict with payload.mass / payload.point; measured: with the "
        "state node's latest identified payload (/state/payload_estimate) once there is one, "
        "the configured payload until then",
        one_of(PAYLOAD_SOURCES),
    ),
)
#: What ValidatedParameters declares ahead of a node's own table.
ROBOT_PARAMETERS = Table(ASSEMBLER_CONFIG) + PAYLOAD_PARAMETERS

_LIST_TYPES = {"double": Parameter.Type.DOUBLE_ARRAY, "int": Parameter.Type.INTEGER_ARRAY}


def declared_descriptor(p: Param) -> ParameterDescriptor:
    """The descriptor rclpy stores and enforces: the description and the rules as text.

    Not the range nor read_only: rclpy checks those before any set-parameters callback and
    refuses with reasons of its own, where the node's rules name the rule broken and say to
    restart; ParameterNode.describe_parameter reports them."""
    unit = "" if p.unit == "-" else f" [{p.unit}]"
    return ParameterDescriptor(
        description=p.description + unit, additional_constraints=p.constraints
    )


def described(stored: ParameterDescriptor, p: Param) -> ParameterDescriptor:
    """``stored`` with ``p``'s range and read_only, as ``ros2 param describe`` shows it."""
    d = copy.deepcopy(stored)
    d.read_only = p.read_only
    if p.range is not None:
        low, high = p.range
        if p.type == "int":
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
    return d


class ParameterNode(Node):
    """A Node whose parameters are declared from tables (:meth:`declare_table`)."""

    def __init__(self, *args: Any, **kwargs: Any):
        self._parameter_table = Table()
        self._parameter_defaults: dict[str, Any] = {}
        super().__init__(*args, **kwargs)

    def declare_table(self, table: Table, robot: AssemblerConfig | None = None) -> dict[str, Any]:
        """Declare every entry with its default (``robot``'s, for one computed from the robot
        description; a list without one unset) and descriptor; their values after overrides."""
        self._parameter_table += table
        defaults = table.defaults(robot)
        self._parameter_defaults.update(defaults)
        for p in table:
            default = defaults[p.name]
            value = _LIST_TYPES[p.type.split("[")[0]] if default is None else default
            self.declare_parameter(p.name, value, declared_descriptor(p))
        return {p.name: self.parameter_value(p.name) for p in table}

    def parameter_value(self, name: str) -> Any:
        """A parameter's value; None for a list declared unset that nobody has set."""
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    def merged_parameters(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Every table entry's value with ``changes`` applied; one not declared yet (the
        declaration sets them one at a time) at its default."""
        merged = {
            n: self.parameter_value(n) if self.has_parameter(n) else d
            for n, d in self._parameter_defaults.items()
        }
        merged.update(changes)
        return merged

    def describe_parameter(self, name: str) -> ParameterDescriptor:
        descriptor = super().describe_parameter(name)
        table = self._parameter_table
        return described(descriptor, table[name]) if name in table else descriptor


S = TypeVar("S")


class ValidatedParameters(Generic[S]):
    """A node's parameters and ``settings``, the immutable snapshot built from them.

    ``assembler_config`` is declared first and fixed for the node's life; then the payload
    (PAYLOAD_PARAMETERS) and the node's own ``table``. Every set, the declaration with its
    overrides included, builds new settings from the merged values with
    ``build(values, config)``, ``config`` being the description with the payload applied;
    ``build`` checks the node's own rules. A ValueError (ConfigError) rejects the whole set
    with its text as the reason, keeping the old values and settings. Readers take
    ``settings`` once per piece of work, so a set during a solve applies to the next one.
    """

    def __init__(
        self,
        node: ParameterNode,
        table: Table,
        build: Callable[[dict[str, Any], AssemblerConfig], S],
    ):
        # before the callback: never refused, and restart-only after
        node.declare_table(Table(ASSEMBLER_CONFIG))
        self.robot = load_config(node.get_parameter("assembler_config").value or None)
        self._node = node
        self._build = build
        self._table = self.declared(table)
        self._config = self.robot
        self._measured: tuple[float, np.ndarray] | None = None  # kg, (3,) m: the estimate
        self._source = False  # the settings carry the measured payload
        self.settings: S  # set by the declaration below, replaced by every accepted set
        node.add_on_set_parameters_callback(self._on_set)
        node.declare_table(PAYLOAD_PARAMETERS + table, self.robot)

    @staticmethod
    def declared(table: Table) -> Table:
        """Every parameter a node with this own ``table`` declares, in order."""
        return ROBOT_PARAMETERS + table

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        fixed = self._table.restart_only(changes)
        if fixed:
            return SetParametersResult(
                successful=False,
                reason=f"{fixed[0]}: fixed at start; restart the node to load another",
            )
        try:
            self._apply(self._node.merged_parameters(changes))
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply(self, merged: dict[str, Any]) -> None:
        """New settings from these values (ValueError, and nothing changes, if refused)."""
        PAYLOAD_PARAMETERS.check(merged)
        mass, point = merged["payload.mass"], merged["payload.point"]
        measured = merged["payload.source"] == "measured" and self._measured is not None
        if measured:
            mass, point = self._measured  # type: ignore[misc]  # not None: checked above
        config = self._with_payload(mass, point)
        settings = self._build(merged, config)
        self._config, self.settings, self._source = config, settings, measured

    @property
    def payload_in_use(self) -> str:
        """Which payload the settings carry, in words (for logs and plan reasons)."""
        c = self._config
        source = "measured" if self._source else "configured"
        point = np.round(c.payload_point, 4).tolist()
        return f"{source} payload {c.payload_mass:.3f} kg at {point} m"

    def use_measured_payload(self, mass: float, point: np.ndarray) -> None:
        """Record an identified payload (kg; (3,) m, end-effector frame); the settings use it
        from now on while ``payload.source`` is ``measured``. ValueError for a non-finite or
        negative mass or a point that is not 3 finite numbers (the old estimate stays)."""
        p = finite_array(np.asarray(point, dtype=float), (3,))
        if p is None or not (np.isfinite(mass) and mass >= 0):
            raise ValueError(
                f"measured payload: expected a finite mass >= 0 kg and 3 finite numbers (m), "
                f"got {mass!r}, {np.asarray(point).tolist()!r}"
            )
        previous, self._measured = self._measured, (float(mass), p)
        try:
            self._apply(self._node.merged_parameters({}))
        except ValueError:
            self._measured = previous
            raise

    def _with_payload(self, mass: float, point: Any) -> AssemblerConfig:
        """The description with this (checked) payload; the same object while the payload is
        unchanged (solver models are cached per config object)."""
        p = np.asarray(point, dtype=float)
        for known in (self._config, self.robot):
            if known.payload_mass == mass and np.array_equal(known.payload_point, p):
                return known
        return self.robot.replace(payload_mass=float(mass), payload_point=p)
