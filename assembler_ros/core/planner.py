"""Trajectory planning front end: naive, trust region, or auto (Section 4).

- ``naive`` (4.1): OPT at the start and goal, then the 24 leg lengths interpolated
  linearly between them, FK at every waypoint, every waypoint checked.
- ``trust`` (4.2): the trust-region iteration of :mod:`trust_region` from the OPT start
  to the OPT goal, densified the same way between its iterates.
- ``auto``: the paper's recommendation: naive first; trust region when the naive path is
  not valid, not force-valid or not behaved.

Every result is timed (:mod:`path_timing`) for the actuator limits of the config and carries
the paper's metrics. A failure is a status with a reason, never an exception.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import threading
import time
from typing import Callable

import numpy as np

from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.methods import Method, values
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions, OptResult
from assembler_ros.core.path_timing import Timing, time_parameterise
from assembler_ros.core.scene import Scene
from assembler_ros.core.trajectory import (
    WAYPOINT_SPACING,
    Interpolation,
    PathMetrics,
    WaypointPath,
    interpolate_legs,
    path_metrics,
    path_through,
)
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.core.trust_region import (
    TrustRegionPath,
    TrustRegionSettings,
    bridge,
    trust_region_path,
)
from assembler_ros.core.trust_region import interpolators as trust_interpolators

METHODS = values(Method)


class PlanStatus(str, enum.Enum):
    OK = "ok"  # a valid path (it may still be over f_max: see the metrics)
    START_INFEASIBLE = "start_infeasible"  # no valid start pose
    GOAL_INFEASIBLE = "goal_infeasible"  # no valid goal pose
    INVALID_WAYPOINT = "invalid_waypoint"  # a waypoint is not a valid pose (naive: FK or validity)
    NO_CONVERGENCE = "no_convergence"  # trust region: not at the goal within its iteration budget
    COLLISION = "collision"  # a waypoint closer than clearance_min to an obstacle or itself


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """status and reason; method: the method that produced the path ("auto:trust", ...).

    path: every waypoint the robot passes (dense: at most ``spacing`` of leg motion apart);
    metrics: the paper's metrics over those waypoints, what the robot will see;
    planned_metrics: the same over the planner's own poses, as the paper counts them (the
    naive waypoints, or the trust-region iterates); timing: waypoint times and velocities.
    path/timing/metrics are None when no path was made; planning_time: s, wall clock.
    """

    status: PlanStatus
    reason: str
    method: str
    path: WaypointPath | None
    timing: Timing | None
    metrics: PathMetrics | None
    planned_metrics: PathMetrics | None
    planning_time: float
    trust_iterations: int = 0


@dataclasses.dataclass(frozen=True)
class PlanSettings:
    method: str = "auto"
    spacing: float = WAYPOINT_SPACING  # m, max leg change between waypoints
    trust: TrustRegionSettings = TrustRegionSettings()
    locks: LegLocks = LegLocks()  # legs held at their lengths at every pose and waypoint
    # obstacles and ground: with a scene (an empty one too) every pose and waypoint is
    # checked by the collision library, self-collision included; None checks none
    scene: Scene | None = None
    clearance_min: float = 0.0  # m, the least distance kept between any two bodies


_MODELS = threading.local()  # a collision model moves its shapes in place: one per thread


def collision_model(config: AssemblerConfig):
    """This thread's CollisionModel of ``config`` (core.collision; built once)."""
    from assembler_ros.core.collision import CollisionModel  # the library only when used

    cached = getattr(_MODELS, "model", None)
    if cached is None or cached[0] is not config:
        _MODELS.model = cached = (config, CollisionModel(config))
    return cached[1]


def first_collision(
    config: AssemblerConfig, T_base_plates: np.ndarray, scene: Scene, clearance_min: float
) -> tuple[int, str] | None:
    """(index, what) of the first stack of (K, N + 1, 4, 4) closer than clearance_min (m)
    between two bodies or to the scene, or None: the collision library's check."""
    for k, c in enumerate(collision_model(config).clearances(T_base_plates, scene)):
        if not c.ok(clearance_min):
            return k, (
                f"{c.pair[0]} and {c.pair[1]} {1e3 * c.distance:.1f} mm apart "
                f"(clearance_min {1e3 * clearance_min:g} mm)"
            )
    return None


def _endpoint(config: AssemblerConfig, goal: np.ndarray, settings: PlanSettings) -> OptResult:
    """OPT at a path end, with the trust region's angle margin so paths can leave it."""
    options = OptOptions(cosine_margin=settings.trust.cosine_margin, locks=settings.locks)
    return solve(config, PoseRequest(goal, options=options))


def plan(
    config: AssemblerConfig,
    goal: np.ndarray,
    start: np.ndarray,
    settings: PlanSettings = PlanSettings(),
    goal_plates: np.ndarray | None = None,
) -> PlanResult:
    """A trajectory from ``start`` to the end-effector ``goal``.

    Args:
        goal: (6,) end-effector goal, TAA [m, rad], base frame.
        start: (6,) an end-effector start (optimised with OPT first), or (N + 1, 4, 4)
            the current plate poses (e.g. measured), used as they are and checked.
        goal_plates: (N + 1, 4, 4) a goal stack already optimised (checked against the
            goal); None optimises the goal with OPT.
    """
    t0 = time.perf_counter()
    if settings.method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {settings.method!r}")
    goal = np.asarray(goal, dtype=float)
    start = np.asarray(start, dtype=float)
    if start.shape == (6,):
        start_opt = _endpoint(config, start, settings)
        start_report, start_status = (
            start_opt.report,
            f"{start_opt.status.value}: {', '.join(start_opt.binding)}",
        )
    elif start.shape == (config.num_sps + 1, 4, 4):
        start_report, start_status = evaluate(config, start), "given"
    else:
        raise ValueError(
            f"start must be a TAA goal (6,) or {config.num_sps + 1} plate poses, got {start.shape}"
        )
    if finite_array(goal, (6,)) is None:
        raise ValueError(
            f"goal must be 6 finite numbers (x y z m, rx ry rz rad), got {goal.tolist()}"
        )

    def failed(status: PlanStatus, reason: str, method: str) -> PlanResult:
        return PlanResult(status, reason, method, None, None, None, None, time.perf_counter() - t0)

    start_locks = settings.locks.broken(config.num_sps, start_report.leg_lengths)
    if not start_report.valid or start_locks:
        names = sorted(
            {v.constraint for v in start_report.violations if v.constraint != "leg_force"}
        ) + [f"locked leg {b}" for b in start_locks]
        return failed(
            PlanStatus.START_INFEASIBLE,
            f"start pose not valid ({start_status}): {', '.join(names)}",
            settings.method,
        )
    T_goal_ee = taa_to_transform(goal)
    if goal_plates is None:
        goal_opt = _endpoint(config, goal, settings)
        goal_report, goal_status = (
            goal_opt.report,
            f"{goal_opt.status.value}: {', '.join(goal_opt.binding)}",
        )
    else:
        goal_report, goal_status = (
            evaluate(config, np.asarray(goal_plates, dtype=float), T_goal_ee),
            "given",
        )
    goal_locks = settings.locks.broken(config.num_sps, goal_report.leg_lengths)
    if not goal_report.valid or goal_locks:
        broken = ", ".join(
            sorted({v.constraint for v in goal_report.violations if v.constraint != "leg_force"})
            + [f"locked leg {b}" for b in goal_locks]
        )
        return failed(
            PlanStatus.GOAL_INFEASIBLE,
            f"goal pose not valid ({goal_status}): {broken}",
            settings.method,
        )
    T_start, T_goal = start_report.T_base_plate, goal_report.T_base_plate
    if settings.scene is not None:
        for status, T, what in (
            (PlanStatus.START_INFEASIBLE, T_start, "start"),
            (PlanStatus.GOAL_INFEASIBLE, T_goal, "goal"),
        ):
            hit = first_collision(config, T[None], settings.scene, settings.clearance_min)
            if hit is not None:
                return failed(status, f"{what} pose collides: {hit[1]}", settings.method)
    methods = (
        [Method.NAIVE, Method.TRUST]
        if settings.method == Method.AUTO
        else [Method(settings.method)]
    )
    for method in methods:
        label = f"auto:{method.value}" if settings.method == Method.AUTO else method.value
        result = _plan_between(config, T_start, T_goal, T_goal_ee, method, settings, label, t0)
        m = result.planned_metrics
        if (
            result.status is PlanStatus.OK
            and m is not None
            and m.valid
            and m.force_valid
            and m.behaved
        ):
            break
    return result


def _checked_path(config: AssemblerConfig, tr: TrustRegionPath, T_goal_ee: np.ndarray):
    """path_through's answer from the dense segments the trust region checked as it
    planned (the same interpolation), the last waypoint checked against the goal."""
    assert tr.segments is not None
    reports = [evaluate(config, tr.poses[0])]
    for seg in tr.segments:
        reports += seg.reports
    reports[-1] = evaluate(config, reports[-1].T_base_plate, T_goal_ee)
    fallbacks = sum(seg.fallbacks for seg in tr.segments)
    return WaypointPath(tuple(reports)), fallbacks, None, list(tr.poses)


def _plan_between(config, T_start, T_goal, T_goal_ee, method, settings, label, t0) -> PlanResult:
    iterations = 0
    interpolators: tuple[Callable[..., Interpolation], ...]
    if method is Method.NAIVE:
        planned_poses, interpolators, join = [T_start, T_goal], (interpolate_legs,), None
        checked, note = None, ""
    else:
        tr = trust_region_path(
            config, T_start, T_goal, settings.trust, settings.spacing, settings.locks
        )
        iterations = tr.iterations
        if not tr.converged:
            return PlanResult(
                PlanStatus.NO_CONVERGENCE,
                tr.reason,
                label,
                None,
                None,
                None,
                None,
                time.perf_counter() - t0,
                iterations,
            )
        planned_poses, interpolators = tr.poses, trust_interpolators(settings.locks)
        checked = tr if tr.segments is not None else None
        # the bound kept but no path within it: say so beside the path returned
        note = f"; {tr.reason}" if checked is None and settings.trust.path_force_tol else ""
        # iterates no interpolation joins validly get a half step between them
        f_ends = max(evaluate(config, T_start).max_force, evaluate(config, T_goal).max_force)
        join = functools.partial(
            bridge, config, f_ends=f_ends, settings=settings.trust, locks=settings.locks
        )
    if checked is not None:
        path, fallbacks, broken, poses = _checked_path(config, checked, T_goal_ee)
    else:
        path, fallbacks, broken, poses = path_through(
            config, planned_poses, T_goal_ee, settings.spacing, interpolators, join
        )
    bridges = len(poses) - len(planned_poses)
    metrics = path_metrics(config, path)
    planned = (
        metrics
        if method is Method.NAIVE
        else path_metrics(
            config,
            WaypointPath(tuple(evaluate(config, p) for p in poses[:-1]) + (path.reports[-1],)),
        )
    )

    def refused(status: PlanStatus, reason: str) -> PlanResult:
        """A path made but not to be executed: no timing."""
        return PlanResult(
            status,
            reason,
            label,
            path,
            None,
            metrics,
            planned,
            time.perf_counter() - t0,
            iterations,
        )

    moved = next(
        (
            k
            for k, r in enumerate(path.reports)
            if settings.locks.broken(config.num_sps, r.leg_lengths)
        ),
        None,
    )
    if broken is not None or not path.valid or moved is not None:
        k = path.first_invalid()
        k = moved if k is None or (moved is not None and moved < k) else k
        if k is not None:
            where = f"waypoint {k}"
        else:  # every waypoint valid: a join broke
            assert broken is not None
            where = f"between poses {broken - 1} and {broken}"
        names = (
            sorted({v.constraint for v in path.reports[k].violations})
            + [
                f"locked leg {b}"
                for b in settings.locks.broken(config.num_sps, path.reports[k].leg_lengths)
            ]
            if k is not None
            else ["no FK solution"]
        )
        return refused(PlanStatus.INVALID_WAYPOINT, f"{where}: {', '.join(names)}")
    if settings.scene is not None:
        stacks = np.array([r.T_base_plate for r in path.reports])
        hit = first_collision(config, stacks, settings.scene, settings.clearance_min)
        if hit is not None:
            return refused(PlanStatus.COLLISION, f"waypoint {hit[0]} of {len(stacks)}: {hit[1]}")
    lengths = path.leg_lengths.reshape(len(path.reports), -1)
    timing = time_parameterise(lengths, config.velocity_max, config.acceleration_max)
    reason = (
        f"{len(path.reports)} waypoints, {fallbacks} placed by N1"
        + (f", {bridges} bridging steps" if bridges else "")
        + note
    )
    return PlanResult(
        PlanStatus.OK,
        reason,
        label,
        path,
        timing,
        metrics,
        planned,
        time.perf_counter() - t0,
        iterations,
    )
