"""The names a user picks from: trajectory planner methods, OPT formulations and the
initial stacks OPT starts from. One ``str`` enum each, shared by the CLI, the main job, the
nodes' parameters and the benches; a member equals its string (``Method.TRUST == "trust"``),
so documents and parameters keep plain strings.
"""

from __future__ import annotations

import enum


class Method(str, enum.Enum):
    """How the planner connects two poses (core/planner.py)."""

    NAIVE = "naive"  # OPT at the ends, straight lines between the leg lengths
    TRUST = "trust"  # the trust-region planner (Section 4)
    AUTO = "auto"  # naive, then trust when naive is not force-valid


class Formulation(str, enum.Enum):
    """The OPT NLP (core/opt.py)."""

    REDUCED = "reduced"  # the driving variables only (ours)
    LITERAL = "literal"  # the paper's QCQP as it stands


class Initialiser(str, enum.Enum):
    """The first stack OPT starts from."""

    SAME = "same"  # the same-SP stack (core/same_sp.py)
    SIK = "sik"  # the SIK stack (core/sik.py)


def values(kind: type[enum.Enum]) -> tuple[str, ...]:
    """The members' strings, in declaration order (argparse choices, messages)."""
    return tuple(m.value for m in kind)
