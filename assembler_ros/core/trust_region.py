"""Trust-region trajectory planning (Section 4.2, Algorithm 1, with NOTES.md).

Each step solves (T1)-(T5) from the current pose: every plate above the base may move at
most eps_pos (m) and rotate at most eps_rot (an angle, converted to the Frobenius
distance 2 sqrt(2) sin(eps_rot / 2) as NOTES.md says) from where it is; the end effector
is free and its payload wrench follows it (T2); the objective trades force terms
(max force above the endpoints' f_max_ends, the average |force| weighted by lambda_avg,
1000 x the excess over f_max) against the SP-frame distance to the goal pose
(E_pos + E_rot / 4), with lambda_force + lambda_pose = 1.

Readings where the paper is silent or loose: a step stagnates when no plate moved more
than eps_pos / 100 in position *and* eps_rot_F / 100 in rotation (the paper's "one of"
would call every pure translation stagnant); stagnation is blamed on the average-force
term only when tau_max is 1 mN below the force bound that binds, min(f_max_ends, f_max)
(4.2.4 names f_max_ends); tau_viol counts the excess over max(f_max, f_max_ends), since
a path to an endpoint over f_max must exceed f_max near it (the paper's force-valid
definition accepts exactly that), and weighting that excess by 1000 would stall every
step next to such an endpoint; a step goes "the wrong way" when
both distance terms of the objective, E_pos and E_rot (T4), grew by 1e-4 or more: the
paper's rationale ("the position-related terms in the objective function have
worsened"), where its global max-distance measure (26) would reject the detours a chain
must make (swinging from one bent-over pose to the other it first rises, away from
both). Convergence uses (26) as the paper does.

Beyond the paper: the path the driver executes, not only the iterates, keeps to the
endpoints' max force. By default (``path_force_tol``) each step's max |force| is a hard
bound ``step_headroom`` below the endpoints' max, and a step is accepted only when its
dense segment (the waypoints the planner will return) is valid and within the endpoints'
max + ``path_force_tol``; otherwise the trust region shrinks for that step. Where no
such path is found, the paper's Algorithm 1 path is returned with the reason.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from assembler_ros.core import symbolic
from assembler_ros.core._casadi import ca
from assembler_ros.core.chain import decompose
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.formulation import FORCE_SCALE
from assembler_ros.core.locks import LegLocks
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.trajectory import (
    WAYPOINT_SPACING,
    Joined,
    interpolate_legs,
    interpolate_sp_poses,
    plate_distance,
)
from assembler_ros.core.transforms import cayley, make_transform

VIOLATION_WEIGHT = 1000.0  # tau_viol weight (NOTES.md)
ROTATION_WEIGHT = 0.25  # E_rot / 4 (T5)
AVG_CULPRIT_MARGIN = 1e-3  # N: stagnation blamed on the average term below f_max_ends - 1 mN
BRIDGE_MIN_STEP = 1e-6  # m and rad: the smallest trust region a bridge step is given
STAGNATION_SHARE = 100  # (27): a step under 1/100 of the trust region has stagnated
WRONG_WAY = 1e-4  # m^2 and squared Frobenius: a step "moves away" from the goal by at least this
WARM_MU_INIT = 1e-6  # barrier of a warm-started step: the last step's point is near-optimal
PATH_FORCE_TOL = 1.0  # N: a dense waypoint may exceed the endpoints' max force by this
MIN_STEP_SCALE = 1 / 32  # a step whose dense segment breaks the bound is halved down to this


def interpolators(locks: LegLocks = LegLocks()) -> tuple:
    """The interpolations that join two iterates, in the order tried: leg lengths first
    (the naive motion), the plates' own motion where that leaves the valid set; with
    locked legs the leg interpolation alone, which keeps them at their lengths."""
    return (interpolate_legs,) if locks else (interpolate_legs, interpolate_sp_poses)


def frobenius_of_angle(angle: float) -> float:
    """||R - I||_F of a rotation by ``angle`` rad: 2 sqrt(2) sin(angle / 2) (NOTES.md)."""
    return 2.0 * math.sqrt(2.0) * math.sin(angle / 2.0)


def angle_of_frobenius(distance: float) -> float:
    """The rotation angle (rad) whose ||R - I||_F is ``distance``.

    The inverse of frobenius_of_angle.
    """
    return 2.0 * math.asin(min(1.0, distance / (2.0 * math.sqrt(2.0))))


@dataclasses.dataclass(frozen=True)
class TrustRegionSettings:
    """Defaults: the paper's Table 3 settings; iteration budget and restarts as in 4.2.4."""

    eps_pos: float = 0.1  # m
    eps_rot: float = math.pi / 6  # rad
    lambda_force: float = 0.04
    lambda_avg: float = 0.05
    max_steps: int = 100  # k_max
    max_stagnations: int = 10  # n_max_stag
    restarts: int = 5  # backtracking: lambda_force / 4 each time
    try_reverse: bool = True
    # Kept clear of the leg-angle and plate-rotation bounds (cosines) by every iterate and
    # the OPT endpoints, so interpolating between two poses does not bulge past a curved
    # bound that both touch.
    cosine_margin: float = 1e-3  # ~0.1 deg at the 55 deg limit
    # each step starts IPOPT from the last accepted step's multipliers (and a small barrier)
    warm_start: bool = True
    # N: every dense waypoint of the path (what the driver executes) stays within the
    # endpoints' max |force| plus this; the iterates are held to the endpoints' max itself.
    # None: the paper's Algorithm 1, whose force terms are soft and which counts only
    # its iterates.
    path_force_tol: float | None = PATH_FORCE_TOL
    # N: with path_force_tol, each step is held this far below the endpoints' max, since
    # the dense path bulges over the line between two iterates that both ride the bound
    step_headroom: float = 5.0


@dataclasses.dataclass(frozen=True)
class TrustRegionPath:
    """poses: the iterates, start first and (when converged) the goal last, each (N + 1, 4, 4).
    iterations: step problems solved over all restarts; reason: why it stopped."""

    poses: list[np.ndarray]
    converged: bool
    iterations: int
    reason: str
    mid_force: float  # N, max |force| over the interior iterates
    # the dense path between consecutive poses, each segment checked against the force
    # bound as it was planned; None where no bound was kept (the paper's Algorithm 1)
    segments: tuple[Joined, ...] | None = None


@dataclasses.dataclass(frozen=True)
class Multipliers:
    """A step's IPOPT multipliers: of the variable bounds (nx,) and of the constraints
    (ng,), in the solver's scaling; the next step starts from them."""

    lam_x: np.ndarray
    lam_g: np.ndarray


class StepModel:
    """The trust-region step NLP of one Assembler, built once; settings enter as parameters."""

    def __init__(self, config: AssemblerConfig):
        self.config = config
        n = config.num_sps
        w = ca.SX.sym("w", 6 * n)  # plates 1..N: p (3), Gibbs vector (3) about the init rotation
        tau = ca.SX.sym("tau", 6 * n)  # scaled leg forces
        tau_abs = ca.SX.sym("tau_abs", 6 * n)
        t, t_viol, t_ends = ca.SX.sym("t"), ca.SX.sym("t_viol"), ca.SX.sym("t_ends")
        R_init = [ca.SX.sym(f"R_init{k}", 3, 3) for k in range(1, n + 1)]
        p_init = [ca.SX.sym(f"p_init{k}", 3) for k in range(1, n + 1)]
        R_goal = [ca.SX.sym(f"R_goal{i}", 3, 3) for i in range(n)]  # SP-frame goal rotations
        p_goal = [ca.SX.sym(f"p_goal{i}", 3) for i in range(n)]
        lam_force, lam_avg, f_ends = (
            ca.SX.sym("lam_force"),
            ca.SX.sym("lam_avg"),
            ca.SX.sym("f_ends"),
        )
        eps_pos, eps_rot_f = ca.SX.sym("eps_pos"), ca.SX.sym("eps_rot_f")
        payload_mass, payload_point = ca.SX.sym("payload_mass"), ca.SX.sym("payload_point", 3)

        plates: list[symbolic.Pose] = [(ca.SX.eye(3), ca.SX.zeros(3, 1))]
        for k in range(n):
            plates.append(
                (R_init[k] @ symbolic.cayley(w[6 * k + 3 : 6 * k + 6]), w[6 * k : 6 * k + 3])
            )
        rows = symbolic.validity_rows(config, plates)
        e_pos, e_rot = ca.SX(0), ca.SX(0)
        for i in range(n):  # (T4), in each SP's frame
            (Rb, pb), (Rt, pt) = plates[i], plates[i + 1]
            e_pos += ca.sumsqr(Rb.T @ (pt - pb) - p_goal[i])
            e_rot += ca.sumsqr(Rb.T @ Rt - R_goal[i])
        limits = []  # (T1): motion limits of plates 1..N, each <= 0
        for k in range(n):
            R, p = plates[k + 1]
            limits += [
                ca.sumsqr(R - R_init[k]) - eps_rot_f**2,
                ca.sumsqr(p - p_init[k]) - eps_pos**2,
            ]
        balance = symbolic.equilibrium_rows(
            config, plates, tau, FORCE_SCALE, payload_mass, payload_point
        )  # (T2)
        epigraphs = ca.vertcat(
            t - tau,
            t + tau,
            tau_abs - tau,
            tau_abs + tau,
            t_viol - t + ca.fmax(config.force_max, f_ends) / FORCE_SCALE,
            t_ends - t + f_ends / FORCE_SCALE,
        )
        force_terms = FORCE_SCALE * (
            t_ends + lam_avg / (6 * n) * ca.sum1(tau_abs) + VIOLATION_WEIGHT * t_viol
        )
        objective = lam_force * force_terms + (1 - lam_force) * (
            e_pos + ROTATION_WEIGHT * e_rot
        )  # (T5)
        x = ca.vertcat(w, tau, tau_abs, t, t_viol, t_ends)
        params = ca.vertcat(
            *[ca.vec(a) for a in R_init],
            *p_init,
            *[ca.vec(a) for a in R_goal],
            *p_goal,
            lam_force,
            lam_avg,
            f_ends,
            eps_pos,
            eps_rot_f,
            payload_mass,
            payload_point,
        )
        g = ca.vertcat(rows.g, *limits, balance, epigraphs)
        self.nlp = {"x": x, "p": params, "f": objective, "g": g}
        self.solver = symbolic.ipopt("trust_step", self.nlp, 500)
        self.rows = rows
        self._tail = (
            np.concatenate(
                [np.full(2 * n, -np.inf), np.zeros(6 * n), np.zeros(int(epigraphs.numel()))]
            ),
            np.concatenate(
                [np.zeros(2 * n), np.zeros(6 * n), np.full(int(epigraphs.numel()), np.inf)]
            ),
        )
        self.nx = int(x.numel())
        self.lbx = np.full(self.nx, -np.inf)
        self.lbx[-3:] = 0.0  # t, t_viol, t_ends >= 0

    @functools.cached_property
    def warm_solver(self) -> ca.Function:
        """The same NLP started from given multipliers: built on the first warm step."""
        return symbolic.ipopt("trust_step", self.nlp, 500, mu_init=WARM_MU_INIT, warm_start=True)

    def step(
        self,
        init: np.ndarray,
        goal_rel: np.ndarray,
        lam_force: float,
        lam_avg: float,
        f_ends: float,
        settings: TrustRegionSettings,
        multipliers: Multipliers | None = None,
        cap: float | None = None,
        locks: LegLocks = LegLocks(),
    ) -> tuple[np.ndarray, float, bool, Multipliers]:
        """One step from ``init`` (N + 1, 4, 4), warm-started from ``multipliers`` (another
        step's) when given; ``cap``: N, a hard bound on the step's max |force| (None: the
        force terms only); ``locks``: legs held at their lengths. Returns (plates, tau_max N,
        success, this step's multipliers)."""
        c, n = self.config, self.config.num_sps
        try:
            f0 = leg_forces(c, init).ravel() / FORCE_SCALE
        except np.linalg.LinAlgError:
            f0 = np.zeros(6 * n)
        x0 = np.concatenate(
            [
                np.concatenate([np.r_[init[k][:3, 3], np.zeros(3)] for k in range(1, n + 1)]),
                f0,
                np.abs(f0),
                [np.abs(f0).max(), 0.0, 0.0],
            ]
        )
        p = np.concatenate(
            [
                *[init[k][:3, :3].ravel(order="F") for k in range(1, n + 1)],
                *[init[k][:3, 3] for k in range(1, n + 1)],
                *[g[:3, :3].ravel(order="F") for g in goal_rel],
                *[g[:3, 3] for g in goal_rel],
                [
                    lam_force,
                    lam_avg,
                    f_ends,
                    settings.eps_pos,
                    frobenius_of_angle(settings.eps_rot),
                    c.payload_mass,
                ],
                c.payload_point,
            ]
        )
        lb, ub = self.rows.bounds(settings.cosine_margin, locks)
        lbg, ubg = np.concatenate([lb, self._tail[0]]), np.concatenate([ub, self._tail[1]])
        ubx = np.full(self.nx, np.inf)
        if cap is not None:
            ubx[-3] = cap / FORCE_SCALE  # t >= every |tau|
            x0[-3] = min(x0[-3], ubx[-3])
        bounds = {"x0": x0, "p": p, "lbx": self.lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if multipliers is None:
            solver, sol = self.solver, self.solver(**bounds)
        else:
            solver = self.warm_solver
            sol = solver(**bounds, lam_x0=multipliers.lam_x, lam_g0=multipliers.lam_g)
        x = np.asarray(sol["x"]).ravel()
        ok = bool(solver.stats()["success"]) and bool(np.all(np.isfinite(x)))
        found = Multipliers(np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel())
        plates = [np.eye(4)]
        for k in range(n):
            plates.append(
                make_transform(
                    init[k + 1][:3, :3] @ cayley(x[6 * k + 3 : 6 * k + 6]), x[6 * k : 6 * k + 3]
                )
            )
        return np.array(plates), float(x[-3]) * FORCE_SCALE, ok, found


@functools.lru_cache(maxsize=4)
def step_model(config: AssemblerConfig) -> StepModel:
    return StepModel(config)


def sp_frame_distance(plates: np.ndarray, goal_rel: np.ndarray) -> tuple[float, float]:
    """(T4): (E_pos, E_rot) of ``plates`` from the SP-frame goal poses ``goal_rel``.

    E_pos = sum_i |p_i^BP - p_i^BP,goal|^2 (m^2), E_rot = sum_i ||R_i^BP - R_i^BP,goal||_F^2.
    """
    rel = decompose(plates)
    e_pos = sum(float(np.sum((r[:3, 3] - g[:3, 3]) ** 2)) for r, g in zip(rel, goal_rel))
    e_rot = sum(float(np.sum((r[:3, :3] - g[:3, :3]) ** 2)) for r, g in zip(rel, goal_rel))
    return e_pos, e_rot


def _max_force(config: AssemblerConfig, plates: np.ndarray) -> float:
    try:
        return float(np.max(np.abs(leg_forces(config, plates))))
    except np.linalg.LinAlgError:
        return float("inf")


@dataclasses.dataclass(frozen=True)
class _Bound:
    """The dense-path force bound of one run: ``limit`` N over every waypoint, checked
    segment by segment as the iterates are accepted."""

    config: AssemblerConfig
    limit: float
    spacing: float
    locks: LegLocks

    def segment(self, start: PoseReport, T_to: np.ndarray) -> Joined | None:
        """The dense segment from ``start`` to ``T_to`` by the first of
        interpolators whose waypoints are all valid, on the locks and within the limit, or
        None."""
        for interpolate in interpolators(self.locks):
            seg = interpolate(self.config, start.T_base_plate, T_to, self.spacing)
            if seg.failed_at is not None:
                continue
            reports = []
            for plates in seg.plates:  # stop at the first waypoint out of bounds
                report = evaluate(self.config, plates)
                if (
                    not report.valid
                    or report.max_force > self.limit
                    or self.locks.broken(self.config.num_sps, report.leg_lengths)
                ):
                    break
                reports.append(report)
            else:
                return Joined(reports, [seg.plates[-1]], seg.fallbacks, True, True)
        return None


def algorithm1(
    config: AssemblerConfig,
    T_start: np.ndarray,
    T_goal: np.ndarray,
    lam_force: float,
    settings: TrustRegionSettings,
    spacing: float = WAYPOINT_SPACING,
    locks: LegLocks = LegLocks(),
) -> tuple[list[np.ndarray], bool, int, str, list[Joined]]:
    """Algorithm 1 from one lambda_force. Returns (poses, converged, steps solved, reason,
    the checked dense segments between the poses: empty when no bound is kept).

    With ``settings.path_force_tol``, every step's max |force| is held (a hard bound)
    ``step_headroom`` below the endpoints' max f_ends (at f_ends while the path is above
    that, as it leaves an endpoint at f_ends), and the step is accepted only when
    its dense segment stays valid and within f_ends + ``path_force_tol`` (and within f_max
    where f_ends is); else it is
    retried with half the trust region, down to ``MIN_STEP_SCALE`` (where a failure counts
    as a stagnation). The trust region grows back by 2 with each accepted step."""
    model = step_model(config)
    goal_rel = decompose(T_goal)
    f_ends = max(_max_force(config, T_start), _max_force(config, T_goal))
    tol = settings.path_force_tol
    # the tolerance never takes a path over f_max between two ends under it (force-valid)
    limit = f_ends + (tol or 0.0)
    if f_ends <= config.force_max:
        limit = min(limit, config.force_max)
    bound = None if tol is None else _Bound(config, limit, spacing, locks)
    # |force| <= 0 is as out of reach as a negative bound, and keeps the NLP well posed
    low = max(0.0, f_ends - settings.step_headroom)
    eps_rot_f = frobenius_of_angle(settings.eps_rot)
    lam_avg = settings.lambda_avg
    poses = [T_start]
    segments: list[Joined] = []
    last = evaluate(config, T_start)
    warm: Multipliers | None = None  # the last accepted step's, with settings.warm_start
    prev_ends = 0.0  # tau_ends of the last accepted pose
    n_stag = solved = 0
    scale = 1.0  # of the trust region, below 1 after a step's segment broke the bound

    def cap(at: PoseReport) -> float | None:
        """The step's bound: the headroom below f_ends, once the path is that low (from an
        endpoint at f_ends no step may reach it: then f_ends itself)."""
        if tol is None:
            return None
        return low if at.max_force <= low + AVG_CULPRIT_MARGIN else f_ends

    while n_stag < settings.max_stagnations and len(poses) <= settings.max_steps:
        init = poses[-1]
        dp, dr = plate_distance(init, T_goal)
        if dp <= settings.eps_pos and dr <= eps_rot_f:  # (26): the goal is one step away
            last_seg = None if bound is None else bound.segment(last, T_goal)
            if bound is None or last_seg is not None:
                if last_seg is not None:
                    segments.append(last_seg)
                return poses + [T_goal], True, solved, f"converged in {len(poses)} steps", segments
        region = settings
        if scale < 1.0:
            region = dataclasses.replace(
                settings, eps_pos=settings.eps_pos * scale, eps_rot=settings.eps_rot * scale
            )
        plates, tau_max, ok, found = model.step(
            init, goal_rel, lam_force, lam_avg, f_ends, region, warm, cap(last), locks
        )
        solved += 1
        if not ok:
            n_stag += 1
            lam_force /= 2
            continue
        moved_p, moved_r = plate_distance(plates, init)
        stagnated = (
            moved_p <= settings.eps_pos / STAGNATION_SHARE
            and moved_r <= eps_rot_f / STAGNATION_SHARE
        )  # (27)
        e_pos, e_rot = sp_frame_distance(init, goal_rel)
        e_pos_new, e_rot_new = sp_frame_distance(plates, goal_rel)
        wrong_way = e_pos_new >= e_pos + WRONG_WAY and e_rot_new >= e_rot + WRONG_WAY
        if stagnated or (wrong_way and prev_ends == 0.0):
            if wrong_way or tau_max <= min(f_ends, config.force_max) - AVG_CULPRIT_MARGIN:
                lam_avg /= 4
            else:
                lam_force /= 2
            n_stag += 1
            continue
        if bound is not None:
            seg = bound.segment(last, plates)
            if seg is None:
                if scale <= MIN_STEP_SCALE:
                    n_stag += 1
                scale = max(scale / 2, MIN_STEP_SCALE)
                continue
            plates = seg.poses[-1]
            segments.append(seg)
            last = seg.reports[-1]
            scale = min(1.0, 2 * scale)
        poses.append(plates)
        prev_ends = max(0.0, tau_max - f_ends)
        if settings.warm_start:
            warm = found
    why = "stagnated" if n_stag >= settings.max_stagnations else "step budget spent"
    return poses, False, solved, f"{why} after {len(poses) - 1} steps", segments


def bridge(
    config: AssemblerConfig,
    T_from: np.ndarray,
    T_to: np.ndarray,
    f_ends: float,
    settings: TrustRegionSettings = TrustRegionSettings(),
    locks: LegLocks = LegLocks(),
) -> np.ndarray | None:
    """A valid stack about half way from ``T_from`` to ``T_to`` (both (N + 1, 4, 4)), for
    two iterates that no interpolation joins validly (the valid set is not convex): one
    step problem (T1)-(T5) from ``T_from`` toward ``T_to`` with the trust region shrunk to
    half their distance, the same validity rows and force terms as every iterate.
    ``f_ends``: N, the path's endpoint force; ``locks``: legs held at their lengths. None
    when the step fails."""
    dp, dr = plate_distance(T_from, T_to)
    half = dataclasses.replace(
        settings,
        eps_pos=max(dp / 2, BRIDGE_MIN_STEP),
        eps_rot=max(angle_of_frobenius(dr / 2), BRIDGE_MIN_STEP),
    )
    goal_rel = decompose(T_to)
    plates, _, ok, _ = step_model(config).step(
        T_from, goal_rel, settings.lambda_force, settings.lambda_avg, f_ends, half, locks=locks
    )
    return plates if ok else None


def trust_region_path(
    config: AssemblerConfig,
    T_start: np.ndarray,
    T_goal: np.ndarray,
    settings: TrustRegionSettings = TrustRegionSettings(),
    spacing: float = WAYPOINT_SPACING,
    locks: LegLocks = LegLocks(),
) -> TrustRegionPath:
    """Algorithm 1 with the backtracking restarts and the reversed try of 4.2.4.

    With ``settings.path_force_tol`` and no path found within that bound, the paper's
    Algorithm 1 (no bound) is run and its path returned, the reason saying so.
    ``spacing``: m, the largest leg change between the dense waypoints checked;
    ``locks``: legs every iterate (and every checked waypoint) holds at their lengths."""
    lam = settings.lambda_force
    total = 0
    for _ in range(settings.restarts + 1):
        poses, converged, solved, reason, segments = algorithm1(
            config, T_start, T_goal, lam, settings, spacing, locks
        )
        total += solved
        if converged:
            break
        lam /= 4
    if not converged and settings.path_force_tol is not None:
        free = trust_region_path(
            config,
            T_start,
            T_goal,
            dataclasses.replace(settings, path_force_tol=None),
            spacing,
            locks,
        )
        return dataclasses.replace(
            free,
            iterations=total + free.iterations,
            reason=f"no path within the endpoints' max force + {settings.path_force_tol:g} N "
            f"({reason}); the unbounded Algorithm 1: {free.reason}",
        )
    if not converged:
        return TrustRegionPath(
            poses, False, total, f"{reason}; {settings.restarts} restarts", float("nan")
        )
    mid = max((_max_force(config, p) for p in poses[1:-1]), default=0.0)
    if settings.path_force_tol is not None:  # no iterate exceeds the ends: none to reverse
        return TrustRegionPath(poses, True, total, reason, mid, tuple(segments))
    ends = max(_max_force(config, T_start), _max_force(config, T_goal))
    if settings.try_reverse and mid > ends:
        back, ok, solved, _, _ = algorithm1(config, T_goal, T_start, lam, settings, spacing, locks)
        total += solved
        back_mid = max((_max_force(config, p) for p in back[1:-1]), default=0.0)
        if ok and back_mid < mid:
            return TrustRegionPath(
                back[::-1], True, total, f"{reason}; reversed run kept", back_mid
            )
    return TrustRegionPath(poses, True, total, reason, mid)
