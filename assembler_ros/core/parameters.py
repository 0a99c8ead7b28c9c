"""Parameter tables: one per node, one entry per parameter, as plain data.

An entry (:class:`Param`) holds what the node declares (name, type, default, the
description and the read_only flag of its descriptor), what its value must keep (rules,
checked on every set) and its unit. ``nodes.parameters`` declares a table on rclpy;
``test/nodes/test_node_parameters.py`` checks each node's ``config/<node>.yaml`` and the
parameter table of its ``msg_docs`` page against it.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator

from assembler_ros.core.checks import is_finite_number, is_integer
from assembler_ros.core.config import ConfigError

if TYPE_CHECKING:
    from assembler_ros.core.config import AssemblerConfig

#: How a refusal reads: the parameter, what it must be, the value refused.
REASON = "{name}: {text}, got {value!r}"


@dataclasses.dataclass(frozen=True)
class Rule:
    """``ok(value)`` or the set is refused with ``form`` filled in. ``text`` says what the
    value must be (it is also the descriptor's constraint text); ``low`` and ``high``
    bound it for the descriptor's range (None: unbounded on that side)."""

    text: str
    ok: Callable[[Any], bool]
    low: float | None = None
    high: float | None = None
    form: str = REASON

    def reason(self, name: str, value: Any) -> str | None:
        """Why ``value`` is refused, or None."""
        return None if self.ok(value) else self.form.format(name=name, text=self.text, value=value)


def number(
    text: str,
    *,
    above: float | None = None,
    low: float | None = None,
    high: float | None = None,
    form: str = REASON,
) -> Rule:
    """A finite int or float (not bool), > ``above``, >= ``low``, <= ``high`` (each if given)."""

    def ok(v: Any) -> bool:
        return (
            is_finite_number(v)
            and (above is None or v > above)
            and (low is None or v >= low)
            and (high is None or v <= high)
        )

    return Rule(text, ok, above if low is None else low, high, form)


def integer(text: str, low: int | None = None, high: int | None = None) -> Rule:
    """An int (not bool) in [low, high] (each end if given)."""
    return Rule(
        text,
        lambda v: is_integer(v) and (low is None or v >= low) and (high is None or v <= high),
        low,
        high,
    )


def one_of(values: Iterable[str]) -> Rule:
    """One of ``values`` (allowed values)."""
    allowed = tuple(values)
    return Rule(f"must be one of {', '.join(allowed)}", lambda v: v in allowed)


#: A parameter type as the docs spell it -> is this a value of it (one element, for a list).
_TYPES: dict[str, Callable[[Any], bool]] = {
    "bool": lambda v: isinstance(v, bool),
    "int": is_integer,
    "double": lambda v: isinstance(v, float),
    "string": lambda v: isinstance(v, str),
}


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter of a node.

    type: ``bool``, ``int``, ``double``, ``string``, or a list of one, ``double[3]``,
    ``int[]`` (the size, if any, is a rule's to check). default: a value of that type
    (rclpy fixes the type from it, so a double's default is a float); None for a list
    declared without a value; or a function of the robot description (AssemblerConfig).
    unit: SI, ``-`` for none. rules: checked in order, the first broken one refuses the
    value. read_only: restart-only, fixed once the node runs.
    """

    name: str
    type: str
    default: Any
    unit: str
    description: str
    rules: Rule | tuple[Rule, ...] = ()
    read_only: bool = False

    def __post_init__(self) -> None:
        element = _TYPES[self.type.split("[")[0]]
        d = self.default
        if callable(d):
            fits = True
        elif self.is_list:
            fits = d is None or (isinstance(d, list) and all(map(element, d)))
        else:
            fits = element(d)
        if not fits:
            raise ValueError(f"{self.name}: default {d!r} is not a {self.type}")

    @property
    def checks(self) -> tuple[Rule, ...]:
        """The rules, in order."""
        return (self.rules,) if isinstance(self.rules, Rule) else self.rules

    @property
    def is_list(self) -> bool:
        return self.type.endswith("]")

    def default_for(self, robot: AssemblerConfig | None) -> Any:
        """The default; one computed from the robot description needs ``robot``."""
        return self.default(robot) if callable(self.default) else self.default

    def reason(self, value: Any) -> str | None:
        """Why ``value`` is refused (the first rule it breaks), or None."""
        return next(filter(None, (r.reason(self.name, value) for r in self.checks)), None)

    @property
    def range(self) -> tuple[float, float] | None:
        """The bounds all rules share, when both ends are bounded."""
        lows = [r.low for r in self.checks if r.low is not None]
        highs = [r.high for r in self.checks if r.high is not None]
        return (max(lows), min(highs)) if lows and highs else None

    @property
    def constraints(self) -> str:
        return "; ".join(r.text for r in self.checks)


class Table:
    """A node's parameters in declaration order (names unique)."""

    def __init__(self, *params: Param):
        self._params = params
        self._by_name = {p.name: p for p in params}
        if len(self._by_name) != len(params):
            raise ValueError(f"parameter declared twice in {[p.name for p in params]}")

    def __iter__(self) -> Iterator[Param]:
        return iter(self._params)

    def __len__(self) -> int:
        return len(self._params)

    def __add__(self, other: Table) -> Table:
        return Table(*self, *other)

    def __getitem__(self, name: str) -> Param:
        return self._by_name[name]

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def defaults(self, robot: AssemblerConfig | None = None) -> dict[str, Any]:
        return {p.name: p.default_for(robot) for p in self}

    def check(self, values: dict[str, Any]) -> None:
        """ConfigError naming the first entry (in table order) whose value in ``values``
        breaks a rule; entries absent from ``values`` are not checked."""
        for p in self:
            if p.name in values and (reason := p.reason(values[p.name])):
                raise ConfigError(reason)

    def restart_only(self, names: Iterable[str]) -> list[str]:
        """Those of ``names`` that are read_only (fixed while the node runs)."""
        return [n for n in names if n in self and self[n].read_only]
