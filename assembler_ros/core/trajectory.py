"""Paths of stacks: leg-space interpolation with FK, and the paper's path metrics (5.3).

A path is a sequence of K waypoints, each a full pose (plates, leg lengths, forces,
validity) as the numpy core sees it, close enough together (``WAYPOINT_SPACING`` of leg
motion) that the leg driver's interpolation between them stays on the checked path.
Waypoints between two planned poses come from interpolating either the leg lengths and
solving each SP's forward kinematics (the naive method: Newton-Raphson warm-started
from the previous waypoint, N1 least squares as the fallback) or each SP's relative
pose (between trust-region iterates, which move the plates).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.fk_n1 import N1_TOL, least_squares_fk
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.transforms import make_transform, matrix_to_rotvec, rotvec_to_matrix

WAYPOINT_SPACING = 0.005  # m: largest leg-length change between consecutive waypoints
BRIDGE_DEPTH = 3  # levels of halving a pair of planned poses no interpolation joins validly
BEHAVED_TOL = 1e-6  # N: mid-path force may equal the endpoint force to within this


@dataclasses.dataclass(frozen=True)
class WaypointPath:
    """K waypoints: the numpy core's report of each, first to last."""

    reports: tuple[PoseReport, ...]

    @property
    def plates(self) -> np.ndarray:
        """(K, N + 1, 4, 4) plate poses, base frame."""
        return np.array([r.T_base_plate for r in self.reports])

    @property
    def leg_lengths(self) -> np.ndarray:
        """(K, N, 6) m."""
        return np.array([r.leg_lengths for r in self.reports])

    @property
    def leg_forces(self) -> np.ndarray:
        """(K, N, 6) N, compression positive."""
        return np.array([r.leg_forces for r in self.reports])

    @property
    def valid(self) -> bool:
        return all(r.valid for r in self.reports)

    def first_invalid(self) -> int | None:
        return next((k for k, r in enumerate(self.reports) if not r.valid), None)


@dataclasses.dataclass(frozen=True)
class PathMetrics:
    """max_force: N over the whole path; max_force_ends: N, the larger endpoint value;
    max_force_mid: N over the interior waypoints (0 with none); behaved: mid <= ends;
    force_valid: every waypoint <= f_max, or behaved with an endpoint over f_max (5.3);
    energy: J, the work the legs must put in (extending under compression, contracting
    under tension; the other two are free); valid: every waypoint kinematically valid.
    behaved_per_leg / force_valid_per_leg: the same with 5.3's "maximum leg forces" read per
    leg: no leg's mid-path |force| exceeds that leg's larger endpoint |force|."""

    max_force: float
    max_force_ends: float
    max_force_mid: float
    behaved: bool
    force_valid: bool
    energy: float
    valid: bool
    behaved_per_leg: bool
    force_valid_per_leg: bool


def path_metrics(config: AssemblerConfig, path: WaypointPath) -> PathMetrics:
    """The metrics of 5.3 over every waypoint of a path."""
    peaks = np.array([r.max_force for r in path.reports])
    ends = float(max(peaks[0], peaks[-1]))
    mid = float(peaks[1:-1].max()) if len(peaks) > 2 else 0.0
    behaved = mid <= ends + BEHAVED_TOL
    under = bool(np.all(peaks <= config.force_max))
    force_valid = under or (behaved and ends > config.force_max)
    legs = np.abs([r.leg_forces for r in path.reports])  # (W, N, 6) N
    per_leg = bool(np.all(legs[1:-1] <= np.maximum(legs[0], legs[-1]) + BEHAVED_TOL))
    return PathMetrics(
        float(peaks.max()),
        ends,
        mid,
        behaved,
        force_valid and path.valid,
        motion_energy(path),
        path.valid,
        per_leg,
        (under or (per_leg and ends > config.force_max)) and path.valid,
    )


def motion_energy(path: WaypointPath) -> float:
    """J: sum over segments and legs of max(0, f dl), f the mean of the segment's end forces.

    Compression f > 0 while extending (dl > 0) costs work, as does tension while
    contracting; the legs are taken to hold the other two for free (5.3).
    """
    f = path.leg_forces
    dl = np.diff(path.leg_lengths, axis=0)
    return float(np.sum(np.maximum(0.0, 0.5 * (f[1:] + f[:-1]) * dl)))


def plate_distance(plates: np.ndarray, other: np.ndarray) -> tuple[float, float]:
    """(26)-(27): max over plates 1..N of |p - p_other| (m) and of ||R - R_other||_F."""
    dp = float(np.max(np.linalg.norm(plates[1:, :3, 3] - other[1:, :3, 3], axis=1)))
    dr = float(np.max(np.linalg.norm(plates[1:, :3, :3] - other[1:, :3, :3], axis=(1, 2))))
    return dp, dr


@dataclasses.dataclass(frozen=True)
class Interpolation:
    """Waypoints strictly after ``from`` up to and including ``to``; fallbacks: waypoints
    placed by N1 (their lengths may differ from the interpolation); failed_at: index into
    the interpolation where no valid pose was found (None when all were)."""

    plates: list[np.ndarray]
    fallbacks: int
    failed_at: int | None


def interpolate_legs(
    config: AssemblerConfig,
    T_from: np.ndarray,
    T_to: np.ndarray,
    spacing: float = WAYPOINT_SPACING,
) -> Interpolation:
    """Waypoints from one stack to another by linear leg-length interpolation and FK.

    Args:
        T_from, T_to: (N + 1, 4, 4) plate poses. The last waypoint is ``T_to`` itself.
    """
    l_from, l_to = chain_leg_lengths(config, T_from), chain_leg_lengths(config, T_to)
    steps = max(1, math.ceil(float(np.max(np.abs(l_to - l_from))) / spacing))
    rel = decompose(T_from)
    out: list[np.ndarray] = []
    fallbacks = 0
    for s in range(1, steps):
        target = l_from + (l_to - l_from) * (s / steps)
        for i, fk in enumerate(chain_forward_kinematics(config.sps, target, rel)):
            if fk.ok:
                rel[i] = fk.T_bottom_top
                continue
            n1 = least_squares_fk(config.sp(i), target[i], rel[i])
            if not n1.ok:
                return Interpolation(out, fallbacks, s)
            rel[i] = n1.T_bottom_top
            fallbacks += n1.residual > N1_TOL
        out.append(compose(rel))
    out.append(np.array(T_to, dtype=float))
    return Interpolation(out, fallbacks, None)


def interpolate_sp_poses(
    config: AssemblerConfig,
    T_from: np.ndarray,
    T_to: np.ndarray,
    spacing: float = WAYPOINT_SPACING,
) -> Interpolation:
    """Waypoints from one stack to another moving every SP's relative pose along its
    geodesic (translation linear, rotation slerp), as a trust-region step moves the
    plates; leg lengths follow by IK, so no FK is needed. Same spacing rule as
    :func:`interpolate_legs` (measured on the endpoints' leg lengths)."""
    l_from, l_to = chain_leg_lengths(config, T_from), chain_leg_lengths(config, T_to)
    steps = max(1, math.ceil(float(np.max(np.abs(l_to - l_from))) / spacing))
    rel_a, rel_b = decompose(T_from), decompose(T_to)
    logs = [matrix_to_rotvec(a[:3, :3].T @ b[:3, :3]) for a, b in zip(rel_a, rel_b)]
    out = []
    for s in range(1, steps):
        u = s / steps
        rel = [
            make_transform(a[:3, :3] @ rotvec_to_matrix(u * w), (1 - u) * a[:3, 3] + u * b[:3, 3])
            for a, b, w in zip(rel_a, rel_b, logs)
        ]
        out.append(compose(np.array(rel)))
    out.append(np.array(T_to, dtype=float))
    return Interpolation(out, 0, None)


Bridge = Callable[[np.ndarray, np.ndarray], "np.ndarray | None"]


def path_through(
    config: AssemblerConfig,
    poses: list[np.ndarray],
    T_goal: np.ndarray | None = None,
    spacing: float = WAYPOINT_SPACING,
    interpolators=(interpolate_legs,),
    bridge: Bridge | None = None,
    bridge_depth: int = BRIDGE_DEPTH,
) -> tuple[WaypointPath, int, int | None, list[np.ndarray]]:
    """The dense path through a list of stacks, each consecutive pair interpolated.

    Args:
        T_goal: (4, 4) the end-effector goal, checked at the last waypoint only.
        interpolators: tried in order for each pair until one gives only valid waypoints
            (:func:`interpolate_legs` is the naive method's motion; trust-region iterates
            fall back to :func:`interpolate_sp_poses` where leg interpolation leaves the
            valid set). The first one's waypoints are kept when none is all valid.
        bridge: for a pair no interpolator joins validly, ``bridge(T_from, T_to)`` gives a
            valid stack between them (or None); both halves are then joined the same way,
            up to ``bridge_depth`` levels (the trust region's half step, see
            ``trust_region.bridge``). None: no bridging (the naive method's straight motion).
    Returns:
        (path, N1 fallbacks, index of the pose pair where interpolation failed or None,
        the poses joined: ``poses`` with every bridge in place).
    """
    reports = [evaluate(config, np.array(poses[0], dtype=float))]
    joined = [reports[0].T_base_plate]
    fallbacks = 0
    for k in range(1, len(poses)):
        goal = T_goal if k == len(poses) - 1 else None
        seg = _join(
            config, reports[-1], poses[k], goal, spacing, interpolators, bridge, bridge_depth
        )
        reports += seg.reports
        joined += seg.poses
        fallbacks += seg.fallbacks
        if not seg.reached:
            return WaypointPath(tuple(reports)), fallbacks, k, joined
    return WaypointPath(tuple(reports)), fallbacks, None, joined


@dataclasses.dataclass(frozen=True)
class Joined:
    """One pair joined: the waypoint reports after its start, the planned poses reached
    after it (bridges, then the pair's end), N1 fallbacks; ``reached`` False if an FK
    failure cut it short, ``valid`` if every waypoint is valid."""

    reports: list[PoseReport]
    poses: list[np.ndarray]
    fallbacks: int
    reached: bool
    valid: bool

    def __add__(self, other: "Joined") -> "Joined":
        return Joined(
            self.reports + other.reports,
            self.poses + other.poses,
            self.fallbacks + other.fallbacks,
            self.reached and other.reached,
            self.valid and other.valid,
        )


def _join(
    config, start: PoseReport, T_to: np.ndarray, goal, spacing, interpolators, bridge, depth
) -> Joined:
    """Join ``start`` to ``T_to``: the first interpolator valid throughout, else a bridge
    and both halves joined again (``depth`` levels), else the first interpolator's try."""
    first: Joined | None = None
    for interpolate in interpolators:
        seg = interpolate(config, start.T_base_plate, T_to, spacing)
        seg_reports = [evaluate(config, p) for p in seg.plates[:-1]] + [
            evaluate(config, seg.plates[-1], goal)
        ]
        reached = seg.failed_at is None
        if not reached:
            seg_reports = seg_reports[:-1]  # the copied endpoint was never reached
        joined = Joined(
            seg_reports,
            [seg.plates[-1]] if reached else [],
            seg.fallbacks,
            reached,
            reached and all(r.valid for r in seg_reports),
        )
        if joined.valid:
            return joined
        first = first or joined
    if bridge is not None and depth > 0:
        mid = bridge(start.T_base_plate, T_to)
        if mid is not None and evaluate(config, mid).valid:
            head = _join(config, start, mid, None, spacing, interpolators, bridge, depth - 1)
            if head.valid:
                both = head + _join(
                    config, head.reports[-1], T_to, goal, spacing, interpolators, bridge, depth - 1
                )
                if both.valid:
                    return both
    assert first is not None, "no interpolator given"
    return first
