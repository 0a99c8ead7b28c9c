"""Table 1: how the dataset's construction moves GEN, SIK and OPT (and Table 2's readings).

Question: Section 5.1 leaves open how an SP pose generated with SP 0's joints is applied
to the odd SPs (whose joint tables are turned 30 deg about z) and whether invalid SP
poses are kept. Three constructions, 1,000 stacks each, seed 1:

- ``ours``: the same relative transform for every SP; SP poses must be valid; a stack
  invalid with the odd SPs' own joints is redrawn (assembler_ros.core.datasets).
- ``legs``: the same six leg lengths on every SP ("applying kinematic operations on each
  constituent SP separately"), i.e. an odd SP's transform is the SP 0 one conjugated by
  Rz(30 deg); valid SP poses; no stack is redrawn.
- ``legs_unfiltered``: as ``legs``, keeping SP poses that break a validity constraint
  (only FK failures and home poses are dropped, as 5.1 states literally).

Per construction and dataset: GEN valid / force-valid / under f_max whether valid or not,
SIK valid / force-valid, OPT
(one same-SP start) valid / force-valid, and Table 2's average reduction read three ways.

Run (repo root, venv): python bench/experiments/dataset_variants.py \
    --out bench/results/experiments/dataset_variants.jsonl
"""

from __future__ import annotations

import collections
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from _cli import arguments

from assembler_ros.core import datasets
from assembler_ros.core.chain import compose
from assembler_ros.core.config import load_config
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.fk import forward_kinematics
from assembler_ros.core.kinematics import kinematic_violations
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import rot_z, rotation_angle, taa_to_transform, transform_to_taa

CONFIG = load_config()
CONSTRUCTIONS = ("ours", "legs", "legs_unfiltered")


def sp_pool(kind: str, n: int, rng: np.random.Generator, filtered: bool) -> np.ndarray:
    """(n, 4, 4) SP poses with SP 0's joints, as datasets.sp_pose_pool, optionally keeping
    invalid ones."""
    if filtered:
        return datasets.sp_pose_pool(CONFIG, n, kind != "uniform", rng, collections.Counter())[0]
    pool = []
    while len(pool) < n:
        fk = forward_kinematics(CONFIG.sp(0), rng.uniform(CONFIG.length_min, CONFIG.length_max, 6))
        if not fk.ok:
            continue
        T = fk.T_bottom_top
        if kind != "uniform" and rotation_angle(T[:3, :3]) < datasets.EXTREME_MIN_ROTATION:
            continue
        pool.append(T)
    return np.array(pool)


def stacks_by_legs(kind: str, n: int, seed: int, filtered: bool) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    pool = sp_pool(kind, n, rng, filtered)
    Rz = np.eye(4)
    Rz[:3, :3] = rot_z(CONFIG.odd_sp_rotation)
    out = []
    for _ in range(n):
        if kind == "repeated":
            rel = np.repeat(pool[rng.integers(len(pool))][None], CONFIG.num_sps, axis=0)
        else:
            rel = pool[rng.integers(len(pool), size=CONFIG.num_sps)].copy()
        for i in range(1, CONFIG.num_sps, 2):
            rel[i] = Rz @ rel[i] @ Rz.T  # the same leg lengths on the turned joint tables
        out.append(compose(rel))
    return out


def solve_one(goal: np.ndarray) -> tuple[bool, bool, list]:
    r = solve(CONFIG, PoseRequest(goal)).report
    return bool(r.valid), bool(r.force_valid), r.leg_forces.tolist()


def reductions(sik, opt) -> dict[str, float]:
    both = [(np.abs(s.leg_forces), np.abs(o[2])) for s, o in zip(sik, opt) if s.valid and o[0]]

    def mean(measure) -> float:
        return float(100 * np.mean([1 - measure(o) / measure(s) for s, o in both]))

    return {
        "avg_reduced_mean_abs": mean(np.mean),
        "avg_reduced_per_sp_max": mean(lambda F: np.mean(np.max(F, axis=1))),
        "avg_max_reduced": mean(np.max),
    }


def run(construction: str, kind: str, n: int, seed: int, pool: ProcessPoolExecutor) -> dict:
    t0 = time.perf_counter()
    if construction == "ours":
        plates = [p for _, p in datasets.generate(CONFIG, kind, n, seed)[0]]
    else:
        plates = stacks_by_legs(kind, n, seed, construction == "legs")
    goals = [transform_to_taa(p[-1]) for p in plates]
    gen = [evaluate(CONFIG, p) for p in plates]
    sik = [evaluate(CONFIG, sik_init(CONFIG, g).T_base_plate, taa_to_transform(g)) for g in goals]
    opt = list(pool.map(solve_one, goals, chunksize=8))
    invalid = collections.Counter(
        kinematic_violations(CONFIG, p)[0].constraint for p, r in zip(plates, gen) if not r.valid
    )
    return {
        "construction": construction,
        "dataset": kind,
        "n": n,
        "seed": seed,
        "gen_valid": sum(r.valid for r in gen),
        "gen_force_valid": sum(r.force_valid for r in gen),
        "gen_under_f_max": sum(bool(r.max_force <= CONFIG.force_max) for r in gen),
        "gen_invalid_first_constraint": dict(invalid),
        "sik_valid": sum(r.valid for r in sik),
        "sik_force_valid": sum(r.force_valid for r in sik),
        "opt_valid": sum(o[0] for o in opt),
        "opt_force_valid": sum(o[1] for o in opt),
        **reductions(sik, opt),
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    args = arguments(__doc__, n=1000)
    with ProcessPoolExecutor(2) as pool, args.out.open("w") as f:
        for construction in CONSTRUCTIONS:
            for kind in ("uniform", "extreme", "repeated"):
                row = run(construction, kind, args.n, args.seed, pool)
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
