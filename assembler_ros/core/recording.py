"""Joint-state recordings: the leg driver's /joint_states as JSON Lines, read back.

One JSON object per message (msg_docs/payload_id.md):

    {"t": 12.34, "name": ["sp0_leg0", ...], "position": [...], "effort": [...]}

``t`` s (any origin, increasing), ``position`` leg lengths m, ``effort`` load-cell forces N
(compression positive), one per ``name``; ``name`` may be left out, meaning every joint in
flat leg order. Names are matched, so any order (and extra joints) will do. A message with a
non-finite value (NaN, an infinity, or null) is ignored and counted (``Recording.ignored``):
a load cell that read nothing there says nothing about the payload.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from assembler_ros.core.checks import is_finite_number
from assembler_ros.core.joints import joint_names


class RecordingError(ValueError):
    """A recording record is malformed (the message names the line)."""


@dataclasses.dataclass(frozen=True)
class Recording:
    """stamps: (K,) s, increasing; lengths: (K, 6N) m and forces: (K, 6N) N, flat leg order;
    ignored: messages left out for a non-finite value."""

    stamps: np.ndarray
    lengths: np.ndarray
    forces: np.ndarray
    ignored: int = 0


def parse_recording(records: Iterable[tuple[int, Any]], num_sps: int) -> Recording:
    """A Recording from (line number, JSON value) pairs, one per message.

    Raises RecordingError naming the line of the first record that is not an object with
    a finite ``t`` later than the one before and a number (or null) in ``position`` and
    ``effort`` for every joint, or when no record with finite values is left.
    """
    names = joint_names(num_sps)
    stamps: list[float] = []
    lengths: list[np.ndarray] = []
    forces: list[np.ndarray] = []
    ignored = 0
    for line, rec in records:
        if not isinstance(rec, dict):
            raise RecordingError(f"line {line}: expected an object with t, position, effort")
        if not is_finite_number(rec.get("t")):
            raise RecordingError(
                f"line {line}: t must be a finite number (s), got {rec.get('t')!r}"
            )
        t = float(rec["t"])
        if stamps and t <= stamps[-1]:
            raise RecordingError(f"line {line}: t {t} s is not after the previous {stamps[-1]} s")
        index, count = _order(rec.get("name"), names, line)
        row = []
        for key in ("position", "effort"):
            v = _numbers(rec.get(key))
            if v is None or v.shape != (count,):
                got = repr(rec.get(key))
                raise RecordingError(
                    f"line {line}: {key} must be {count} numbers, one per joint, got "
                    + (got if len(got) <= 80 else got[:77] + "...")
                )
            row.append(v[index])
        if not (np.all(np.isfinite(row[0])) and np.all(np.isfinite(row[1]))):
            ignored += 1
            continue
        stamps.append(t)
        lengths.append(row[0])
        forces.append(row[1])
    if not stamps:
        raise RecordingError(
            "no records" + (f" with finite values ({ignored} ignored)" if ignored else "")
        )
    return Recording(np.array(stamps, dtype=float), np.array(lengths), np.array(forces), ignored)


def _numbers(value: Any) -> np.ndarray | None:
    """A list of numbers (null read as NaN) as a float array; None if it is not one."""
    if not isinstance(value, list) or not all(
        v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value
    ):
        return None
    return np.array([math.nan if v is None else v for v in value], dtype=float)


def _order(name: Any, names: list[str], line: int) -> tuple[np.ndarray, int]:
    """(where each flat-order joint stands in the record's arrays, their length)."""
    if name is None:
        return np.arange(len(names)), len(names)
    if not isinstance(name, list) or not all(isinstance(n, str) for n in name):
        raise RecordingError(f"line {line}: name must be a list of joint names")
    where = {n: k for k, n in enumerate(name)}
    if len(where) != len(name):
        raise RecordingError(f"line {line}: a joint is named twice")
    missing = [n for n in names if n not in where]
    if missing:
        raise RecordingError(f"line {line}: missing joints {missing}")
    return np.array([where[n] for n in names]), len(name)
