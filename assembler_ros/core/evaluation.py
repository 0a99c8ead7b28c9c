"""One call that says everything about a stack: validity, leg lengths and forces."""

from __future__ import annotations

import dataclasses

import numpy as np

from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.kinematics import (
    VALIDITY_TOL,
    Violation,
    chain_leg_lengths,
    kinematic_violations,
)
from assembler_ros.core.statics import leg_forces


@dataclasses.dataclass(frozen=True)
class PoseReport:
    """A stack as the numpy core sees it.

    Attributes:
        T_base_plate: (N + 1, 4, 4) plate poses, base frame.
        leg_lengths: (N, 6) m.
        leg_forces: (N, 6) N, compression positive; NaN where the statics are singular.
        max_force: N, max |leg force| (NaN when singular).
        valid: every kinematic constraint holds (and the goal, when given).
        force_valid: valid and max_force <= f_max.
        violations: kinematic violations, then any leg_force ones (margin f_max - |f|).
    """

    T_base_plate: np.ndarray
    leg_lengths: np.ndarray
    leg_forces: np.ndarray
    max_force: float
    valid: bool
    force_valid: bool
    violations: tuple[Violation, ...]


def evaluate(
    config: AssemblerConfig, T_base_plate: np.ndarray, T_base_goal: np.ndarray | None = None
) -> PoseReport:
    """Validity, leg lengths and static leg forces of a stack (N + 1, 4, 4)."""
    violations = kinematic_violations(config, T_base_plate, T_base_goal)
    valid = not violations
    try:
        forces = leg_forces(config, T_base_plate)
    except np.linalg.LinAlgError:
        forces = np.full((config.num_sps, 6), np.nan)
        violations.append(Violation(None, None, "statics_singular", float("nan")))
    else:
        margin = config.force_max - np.abs(forces)
        for i, j in zip(*np.nonzero(margin < -VALIDITY_TOL)):
            violations.append(Violation(int(i), int(j), "leg_force", float(margin[i, j])))
    max_force = float(np.max(np.abs(forces)))
    force_valid = valid and max_force <= config.force_max
    return PoseReport(
        T_base_plate=T_base_plate,
        leg_lengths=chain_leg_lengths(config, T_base_plate),
        leg_forces=forces,
        max_force=max_force,
        valid=valid,
        force_valid=force_valid,
        violations=tuple(violations),
    )
