"""The pose document: the JSON form of a stack that every tool reads and writes.

Schema (msg_docs/pose_document.md)::

    {"plates": [{"position": [x, y, z], "rotation_vector": [rx, ry, rz]}, ...],
     "leg_lengths": [[6 floats] x N], "leg_forces": [[6 floats] x N],
     "max_force": float, "valid": bool, "force_valid": bool,
     "violations": [{"sp": i, "leg": j or null, "constraint": "name", "margin": float}, ...]}

``plates`` are N + 1, base first; ``leg_lengths`` in m, ``leg_forces`` in N with
compression > 0. Indices are 0-based. A number the core could not compute (singular
statics) is null.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from assembler_ros.core.chain import plates_from_taa, plates_to_taa
from assembler_ros.core.checks import finite_array
from assembler_ros.core.evaluation import PoseReport


class DocumentError(ValueError):
    """A pose document or goal is malformed."""


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def to_document(report: PoseReport) -> dict[str, Any]:
    """The pose document of a report (plain JSON types, no NaN)."""
    taa = plates_to_taa(report.T_base_plate)
    return {
        "plates": [
            {"position": row[:3].tolist(), "rotation_vector": row[3:].tolist()} for row in taa
        ],
        "leg_lengths": report.leg_lengths.tolist(),
        "leg_forces": [[_num(f) for f in row] for row in report.leg_forces],
        "max_force": _num(report.max_force),
        "valid": report.valid,
        "force_valid": report.force_valid,
        "violations": [
            {"sp": v.sp, "leg": v.leg, "constraint": v.constraint, "margin": _num(v.margin)}
            for v in report.violations
        ],
    }


def _vector(value: Any, size: int, what: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise DocumentError(f"{what}: expected a list of {size} numbers, got {value!r}")
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
        raise DocumentError(f"{what}: expected numbers, got {value!r}")
    v = finite_array(value)
    if v is None:
        raise DocumentError(f"{what}: NaN or infinite value in {value!r}")
    return v


def plates_from_document(doc: Any, num_sps: int) -> np.ndarray:
    """(N + 1, 4, 4) plate poses from a pose document's ``plates`` (other keys ignored)."""
    if not isinstance(doc, dict) or "plates" not in doc:
        raise DocumentError("pose document: expected a JSON object with a 'plates' list")
    plates = doc["plates"]
    if not isinstance(plates, list) or len(plates) != num_sps + 1:
        got = len(plates) if isinstance(plates, list) else type(plates).__name__
        raise DocumentError(
            f"pose document: expected {num_sps + 1} plates (base first) "
            f"for {num_sps} SPs, got {got}"
        )
    rows = []
    for i, plate in enumerate(plates):
        if not isinstance(plate, dict):
            raise DocumentError(
                f"plates[{i}]: expected an object with position and rotation_vector"
            )
        rows.append(
            np.concatenate(
                [
                    _vector(plate.get("position"), 3, f"plates[{i}].position"),
                    _vector(plate.get("rotation_vector"), 3, f"plates[{i}].rotation_vector"),
                ]
            )
        )
    return plates_from_taa(np.array(rows))


def parse_goal(value: Any, what: str = "goal") -> np.ndarray:
    """(6,) TAA goal [x, y, z (m), rx, ry, rz (rad)], checked finite."""
    return _vector(value, 6, what)
