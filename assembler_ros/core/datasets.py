"""Pose datasets of Section 5.1 (with NOTES.md): Uniform, Extreme and Repeated stacks.

SP poses: FK (from the rest pose) of six leg lengths drawn uniformly from
[L_min, L_max], dropping FK failures, invalid poses and poses at home; Extreme keeps
only rotations of at least 30 deg. SP poses are generated with SP 0's geometry into a
pool as large as the dataset (the paper's 10,000-pose files for 10,000 stacks).
Stacks: Uniform and Extreme draw one pool pose per SP independently; Repeated draws
one Extreme pose and uses it for every SP. A stack is kept only when it is valid with
every SP's own joint tables (odd SPs are rotated 30 deg), so the generated stack (the
GEN row of Table 1) is valid by construction; rejected stacks are counted by reason.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math
import time
from typing import Iterator

import numpy as np

from assembler_ros.core.chain import compose
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.fk import forward_kinematics
from assembler_ros.core.kinematics import VALIDITY_TOL, kinematic_violations, sp_margins
from assembler_ros.core.transforms import rotation_angle, transform_to_taa

EXTREME_MIN_ROTATION = math.radians(30.0)
DRAWS_PER_STACK = 1000  # invalid stack draws allowed per requested stack before giving up
HOME_TOL = 1e-6  # m and rad: an FK answer this close to rest counts as collapsed to home


class Kind(str, enum.Enum):
    UNIFORM = "uniform"
    EXTREME = "extreme"
    REPEATED = "repeated"


@dataclasses.dataclass(frozen=True)
class DatasetSummary:
    """What a generation run did. rejected: reason -> count, for SP candidates
    (``fk_failed``, ``home``, ``rotation_below_30deg``, ``invalid:<constraint>``)
    and for stacks (``stack_invalid:<constraint>``)."""

    kind: Kind
    stacks: int
    seed: int
    sp_candidates: int
    sp_poses: int
    stack_candidates: int
    rejected: dict[str, int]
    seconds: float

    def describe(self) -> str:
        reasons = ", ".join(
            f"{k} {v}" for k, v in sorted(self.rejected.items(), key=lambda kv: -kv[1])
        )
        return (
            f"{self.kind.value}: {self.stacks} stacks (seed {self.seed}) in {self.seconds:.1f} s; "
            f"{self.sp_poses} SP poses from {self.sp_candidates} candidates, "
            f"{self.stacks} stacks from {self.stack_candidates} candidates; "
            f"rejected: {reasons or 'none'}"
        )


def _sp_rejection(
    config: AssemblerConfig, lengths: np.ndarray, extreme: bool
) -> tuple[np.ndarray | None, str | None]:
    sp = config.sp(0)
    result = forward_kinematics(sp, lengths)
    if not result.ok:
        return None, "fk_failed"
    T = result.T_bottom_top
    rest = sp.T_bottom_top_rest
    if (
        np.max(np.abs(T[:3, 3] - rest[:3, 3])) < HOME_TOL
        and rotation_angle(rest[:3, :3].T @ T[:3, :3]) < HOME_TOL
    ):
        return None, "home"
    for name, margins in sp_margins(sp, T).items():
        if np.any(margins < -VALIDITY_TOL):
            return None, f"invalid:{name}"
    if extreme and rotation_angle(T[:3, :3]) < EXTREME_MIN_ROTATION:
        return None, "rotation_below_30deg"
    return T, None


def sp_pose_pool(
    config: AssemblerConfig,
    size: int,
    extreme: bool,
    rng: np.random.Generator,
    rejected: collections.Counter,
    progress=None,
) -> tuple[np.ndarray, int]:
    """(size, 4, 4) valid SP poses and the number of candidates tried."""
    pool: list[np.ndarray] = []
    tried = 0
    while len(pool) < size:
        tried += 1
        T, reason = _sp_rejection(
            config, rng.uniform(config.length_min, config.length_max, 6), extreme
        )
        if T is None:
            rejected[reason] += 1
        else:
            pool.append(T)
            if progress is not None:
                progress.update(1)
    return np.array(pool), tried


def generate(
    config: AssemblerConfig,
    kind: Kind | str,
    n: int,
    seed: int,
    progress_factory=None,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], DatasetSummary]:
    """Generate ``n`` stacks deterministically for ``seed``.

    Args:
        progress_factory: optional callable(total, desc) -> object with update(k) and
            close() (e.g. tqdm); called once for the SP pool and once for the stacks.
    Returns:
        ([(goal_taa (6,), T_base_plate (N + 1, 4, 4)), ...], summary); goal_taa is plate
        N's pose in the base frame, TAA [m, rad].
    """
    kind = Kind(kind)
    if n < 1:
        raise ValueError(f"dataset size must be at least 1, got {n}")
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    rejected: collections.Counter = collections.Counter()

    def bar(total: int, desc: str):
        return progress_factory(total, desc) if progress_factory else None

    pool_bar = bar(n, f"{kind.value} SP poses")
    pool, tried = sp_pose_pool(config, n, kind is not Kind.UNIFORM, rng, rejected, pool_bar)
    if pool_bar is not None:
        pool_bar.close()
    stacks: list[tuple[np.ndarray, np.ndarray]] = []
    stack_bar = bar(n, f"{kind.value} stacks")
    candidates = 0
    for plates in _stack_candidates(config, kind, pool, rng):
        candidates += 1
        violations = kinematic_violations(config, plates)
        if violations:
            rejected[f"stack_invalid:{violations[0].constraint}"] += 1
            if candidates > DRAWS_PER_STACK * n:
                raise RuntimeError(
                    f"{kind.value}: no valid stack in {candidates} draws; check the config"
                )
            continue
        stacks.append((transform_to_taa(plates[-1]), plates))
        if stack_bar is not None:
            stack_bar.update(1)
        if len(stacks) == n:
            break
    if stack_bar is not None:
        stack_bar.close()
    summary = DatasetSummary(
        kind, n, seed, tried, len(pool), candidates, dict(rejected), time.perf_counter() - start
    )
    return stacks, summary


def _stack_candidates(
    config: AssemblerConfig, kind: Kind, pool: np.ndarray, rng: np.random.Generator
) -> Iterator[np.ndarray]:
    n_sp = config.num_sps
    while True:
        if kind is Kind.REPEATED:
            rel = np.repeat(pool[rng.integers(len(pool))][None], n_sp, axis=0)
        else:
            rel = pool[rng.integers(len(pool), size=n_sp)]
        yield compose(rel)
