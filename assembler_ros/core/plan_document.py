"""The trajectory document (JSON) and the 24-leg JointTrajectory layout of a plan.

Schema in msg_docs/trajectory_document.md. Joints are named and ordered as core/joints.py says.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from assembler_ros.core.joints import joint_names
from assembler_ros.core.pose_document import to_document

if TYPE_CHECKING:  # a plan's layout needs no planner: the FK-only state node imports this
    from assembler_ros.core.planner import PlanResult


@dataclasses.dataclass(frozen=True)
class JointTrajectoryArrays:
    """What a trajectory_msgs/JointTrajectory carries, as arrays (K points, M = 6N joints).

    times: (K,) s from start; positions: (K, M) m; velocities: (K, M) m/s;
    efforts: (K, M) N, the predicted leg forces (compression positive).
    """

    joint_names: list[str]
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    efforts: np.ndarray


def joint_trajectory(result: PlanResult) -> JointTrajectoryArrays:
    """The plan's waypoints as JointTrajectory arrays; raises ValueError without a timed path."""
    if result.path is None or result.timing is None:
        raise ValueError(f"no trajectory to send: {result.status.value} ({result.reason})")
    k = len(result.path.reports)
    positions = result.path.leg_lengths.reshape(k, -1)
    return JointTrajectoryArrays(
        joint_names(positions.shape[1] // 6),
        result.timing.times,
        positions,
        result.timing.velocities,
        result.path.leg_forces.reshape(k, -1),
    )


def _metrics(m) -> dict[str, Any] | None:
    return None if m is None else {f.name: getattr(m, f.name) for f in dataclasses.fields(m)}


def to_trajectory_document(
    result: PlanResult, start: np.ndarray | None, goal: np.ndarray
) -> dict[str, Any]:
    """The trajectory document of a plan (waypoints as pose documents, times, metrics)."""
    doc: dict[str, Any] = {
        "start": None if start is None else np.asarray(start, dtype=float).tolist(),
        "goal": np.asarray(goal, dtype=float).tolist(),
        "method": result.method,
        "status": result.status.value,
        "reason": result.reason,
        "planning_time": result.planning_time,
        "trust_iterations": result.trust_iterations,
        "metrics": _metrics(result.metrics),
        "planned_metrics": _metrics(result.planned_metrics),
        "duration": None if result.timing is None else result.timing.duration,
        "joint_names": None,
        "times": None,
        "velocities": None,
        "waypoints": [] if result.path is None else [to_document(r) for r in result.path.reports],
    }
    if result.timing is not None:
        jt = joint_trajectory(result)
        doc.update(
            joint_names=jt.joint_names, times=jt.times.tolist(), velocities=jt.velocities.tolist()
        )
    return doc
