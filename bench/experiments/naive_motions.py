"""Table 3 naive force-valid: which naive motion between the OPT endpoints gives the paper's.

Question: the paper's naive paths carry far higher forces than ours (its trust region
improves on them by "as high as a factor of 5", ours by at most ~2, and its naive
force-valid shares are 78.5 / 75.1 / 19.7 % against our 98.2 / 95.8 / 66.5 %). Is it the
motion? 4.1 interpolates "the vector of leg lengths" linearly and solves FK at each
target, Newton-Raphson first; it does not say from which guess. On the first n pairs
(k, k + 1) of the committed trajectories run (datasets of 1,000 stacks, seed 1; the same
OPT endpoints, with the trust region's angle margin), each pair is moved five ways:

- ``legs_fk``: ours (the planner's naive method: leg lengths linear, FK warm-started
  from the previous waypoint);
- ``legs_fk_home``: leg lengths linear, FK at every waypoint from the SPs' rest pose
  (4.1 leaves the Newton-Raphson start open);
- ``sp_pose``: each SP's relative pose along its geodesic, legs by IK
  (``trajectory.interpolate_sp_poses``);
- ``plate_pose``: each plate's base-frame pose interpolated (translation linear,
  rotation slerp), legs by IK;
- ``ee_sik``: the end-effector pose interpolated the same way and every interior waypoint
  re-solved by SIK (the OPT endpoints kept at the ends; not 4.1's wording, a bound on
  how high a force-ignorant motion through heuristic stacks goes).

Waypoints: as many as the planner's rule gives (5 mm of largest leg change between the
endpoints' leg lengths). Per pair and motion: valid (every waypoint a valid pose; the
last one at the goal), valid with only end-effector misses, max |force| along the path
and at the endpoints, behaved and force-valid by 5.3 (``trajectory.path_metrics``), and
the trust region's max force for the same pair from the committed raw rows
(``bench/results/trajectories/pairs.jsonl.gz``, every waypoint). The printed summary per
dataset and motion: % valid, % force-valid (5.3; and by forces alone, validity ignored),
the max-force distribution and the naive / trust force factor (median, p90, max, share
>= 2). ``legs_fk`` must reproduce the committed naive rows (``matches_committed``).

Run (repo root, venv): nice -n 19 python bench/experiments/naive_motions.py -n 200 \
    --out bench/results/experiments/naive_motions.jsonl.gz
"""

from __future__ import annotations

import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from _cli import arguments, open_out

from assembler_ros.bench import raw
from assembler_ros.bench.poses import KINDS, load_or_generate
from assembler_ros.bench.trajectories import PAIRS_FILE, PAPER_TABLE3
from assembler_ros.core.chain import compose
from assembler_ros.core.config import load_config
from assembler_ros.core.evaluation import evaluate
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptOptions
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.core.sik import sik_init
from assembler_ros.core.trajectory import (
    WAYPOINT_SPACING,
    WaypointPath,
    interpolate_sp_poses,
    path_metrics,
    plate_distance,
)
from assembler_ros.core.transforms import (
    make_transform,
    matrix_to_rotvec,
    rotvec_to_matrix,
    taa_to_transform,
    transform_to_taa,
)

CONFIG = load_config()
SETTINGS = PlanSettings(method="naive")
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "trajectories"
COMMITTED_N = 1000  # stacks per dataset behind the committed pairs (run.json)
MOTIONS = ("legs_fk", "legs_fk_home", "sp_pose", "plate_pose", "ee_sik")
JUMP = 0.05  # m: a plate moving more than this between waypoints counts as a jump
EE_ONLY = {"end_effector_position", "end_effector_rotation"}


def steps_between(T_from: np.ndarray, T_to: np.ndarray) -> int:
    """The planner's waypoint count: 5 mm of the largest leg change."""
    dl = chain_leg_lengths(CONFIG, T_to) - chain_leg_lengths(CONFIG, T_from)
    return max(1, math.ceil(float(np.max(np.abs(dl))) / WAYPOINT_SPACING))


def slerp_poses(T_from: np.ndarray, T_to: np.ndarray, u: float) -> np.ndarray:
    """(..., 4, 4) poses a fraction u of the way: translation linear, rotation along its
    geodesic (slerp), each in the frame the poses are given in."""
    out = []
    for a, b in zip(np.reshape(T_from, (-1, 4, 4)), np.reshape(T_to, (-1, 4, 4))):
        w = matrix_to_rotvec(a[:3, :3].T @ b[:3, :3])
        out.append(
            make_transform(a[:3, :3] @ rotvec_to_matrix(u * w), (1 - u) * a[:3, 3] + u * b[:3, 3])
        )
    return np.array(out).reshape(np.shape(T_from))


def legs_fk_home(T_from: np.ndarray, T_to: np.ndarray) -> list[np.ndarray] | None:
    """Leg lengths linear, FK of every waypoint from the SPs' rest poses; None when FK
    fails at a waypoint."""
    l_a, l_b = chain_leg_lengths(CONFIG, T_from), chain_leg_lengths(CONFIG, T_to)
    steps = steps_between(T_from, T_to)
    out = [T_from]
    for s in range(1, steps):
        fk = chain_forward_kinematics(CONFIG.sps, l_a + (l_b - l_a) * (s / steps))
        if not all(r.ok for r in fk):
            return None
        out.append(compose(np.array([r.T_bottom_top for r in fk])))
    return out + [T_to]


def ee_sik(T_from: np.ndarray, T_to: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(stacks, end-effector targets): the end effector slerped, SIK at the interior."""
    steps = steps_between(T_from, T_to)
    ees = [slerp_poses(T_from[-1], T_to[-1], s / steps) for s in range(steps + 1)]
    stacks = [T_from] + [sik_init(CONFIG, transform_to_taa(T)).T_base_plate for T in ees[1:-1]]
    return stacks + [T_to], ees


def measure(stacks: list[np.ndarray], ees: list[np.ndarray], T_goal: np.ndarray) -> dict:
    """The 5.3 metrics of a path of stacks; interior waypoints checked against ``ees``
    where given (SIK's targets), the last against the goal."""
    reports = [
        evaluate(CONFIG, T, T_goal if k == len(stacks) - 1 else (ees[k] if ees else None))
        for k, T in enumerate(stacks)
    ]
    m = path_metrics(CONFIG, WaypointPath(tuple(reports)))
    peaks = np.array([r.max_force for r in reports])
    jumps = sum(plate_distance(a, b)[0] > JUMP for a, b in zip(stacks[:-1], stacks[1:]))
    return {
        "reached": True,
        "valid": m.valid,
        "valid_but_ee": all(
            r.valid
            or {v.constraint for v in r.violations if v.constraint != "leg_force"} <= EE_ONLY
            for r in reports
        ),
        "max_force": m.max_force,
        "max_force_ends": m.max_force_ends,
        "behaved": m.behaved,
        "force_valid": m.force_valid,
        "force_valid_forces_only": bool(
            np.all(peaks <= CONFIG.force_max)
            or (m.behaved and m.max_force_ends > CONFIG.force_max)
        ),
        "force_valid_per_leg": m.force_valid_per_leg,
        "violations": sorted(
            {v.constraint for r in reports for v in r.violations if v.constraint != "leg_force"}
        ),
        "waypoints": len(stacks),
        "jumps": int(jumps),
    }


def motions(job: tuple[np.ndarray, np.ndarray, np.ndarray]) -> dict[str, dict]:
    """Every motion of one pair (goal TAA, start stack, goal stack)."""
    goal, T_a, T_b = job
    T_goal = taa_to_transform(goal)
    out: dict[str, dict] = {}
    ours = plan(CONFIG, goal, T_a, SETTINGS, goal_plates=T_b)
    if ours.path is None:
        out["legs_fk"] = {"reached": False, "status": ours.status.value}
    else:
        m = measure(list(ours.path.plates), [], T_goal)
        if ours.status is not PlanStatus.OK:  # an invalid waypoint, or FK cut the path short
            m.update(valid=False, force_valid=False, force_valid_per_leg=False)
            m["reached"] = "no FK solution" not in ours.reason
        out["legs_fk"] = {**m, "status": ours.status.value}
    home = legs_fk_home(T_a, T_b)
    out["legs_fk_home"] = {"reached": False} if home is None else measure(home, [], T_goal)
    out["sp_pose"] = measure([T_a] + interpolate_sp_poses(CONFIG, T_a, T_b).plates, [], T_goal)
    steps = steps_between(T_a, T_b)
    plates = [T_a] + [slerp_poses(T_a, T_b, s / steps) for s in range(1, steps)] + [T_b]
    out["plate_pose"] = measure(plates, [], T_goal)
    out["ee_sik"] = measure(*ee_sik(T_a, T_b), T_goal)
    return out


def endpoint(goal: np.ndarray) -> np.ndarray | None:
    """The trajectories bench's OPT endpoint (the trust region's angle margin)."""
    options = OptOptions(cosine_margin=SETTINGS.trust.cosine_margin)
    report = solve(CONFIG, PoseRequest(goal, options=options)).report
    return report.T_base_plate if report.valid else None


def goals_of(kind: str) -> list[np.ndarray]:
    return load_or_generate(CONFIG, kind, COMMITTED_N, 1, None)[0]


def summary(kind: str, n: int, rows: list[dict], motion: str) -> dict:
    rs = [r for r in rows if r["motion"] == motion]
    done = [r for r in rs if r.get("reached") and "max_force" in r]
    paired = [r for r in done if r["trust_max_force"]]
    factor = np.array([r["max_force"] / r["trust_max_force"] for r in paired])
    valid_factor = np.array([r["max_force"] / r["trust_max_force"] for r in paired if r["valid"]])
    f = np.array([r["max_force"] for r in done])
    paper = PAPER_TABLE3[kind]["naive"][1]

    def pct(key: str) -> float:
        return round(100 * sum(bool(r.get(key)) for r in rs) / n, 1)

    def dist(a: np.ndarray) -> dict:
        if not len(a):
            return {}
        return {
            "median": round(float(np.median(a)), 3),
            "p90": round(float(np.percentile(a, 90)), 3),
            "max": round(float(a.max()), 3),
            "share_ge_2": round(100 * float(np.mean(a >= 2)), 1),
        }

    out = {
        "dataset": kind,
        "motion": motion,
        "pairs": n,
        "paper_force_valid": paper,
        "pct_reached": pct("reached"),
        "pct_valid": pct("valid"),
        "pct_valid_but_ee": pct("valid_but_ee"),
        "pct_force_valid": pct("force_valid"),
        "pct_force_valid_forces_only": pct("force_valid_forces_only"),
        "pct_force_valid_per_leg": pct("force_valid_per_leg"),
        "pct_with_jumps": pct("jumps"),
        "max_force_median": round(float(np.median(f)), 1) if len(f) else None,
        "max_force_p90": round(float(np.percentile(f, 90)), 1) if len(f) else None,
        "factor_over_trust": dist(factor),
        "factor_over_trust_valid_only": dist(valid_factor),
    }
    if motion == "legs_fk":
        out["matches_committed"] = sum(
            r["committed_naive_max_force"] is not None
            and abs(r["max_force"] - r["committed_naive_max_force"]) < 1e-6
            for r in done
        )
        out["committed_pct_force_valid"] = round(
            100 * sum(bool(r["committed_naive_force_valid"]) for r in rs) / n, 1
        )
    return out


def main() -> None:
    args = arguments(__doc__, n=200)
    n = args.n
    assert args.seed == 1 and n < COMMITTED_N, "the committed run's pairs: seed 1, n < 1000"
    committed = {
        (r["dataset"], r["start"], r["method"]): r for r in raw.read_rows(COMMITTED / PAIRS_FILE)
    }
    with ProcessPoolExecutor(2) as pool, open_out(args.out) as f:
        all_goals = dict(zip(KINDS, pool.map(goals_of, KINDS)))
        summaries = []
        for kind in KINDS:
            goals = all_goals[kind][: n + 1]
            stacks = list(pool.map(endpoint, goals, chunksize=4))
            ks = [k for k in range(n) if stacks[k] is not None and stacks[k + 1] is not None]
            jobs = [(goals[k + 1], stacks[k], stacks[k + 1]) for k in ks]
            rows = []
            for k, result in zip(ks, pool.map(motions, jobs, chunksize=2)):
                trust = committed[(kind, k, "trust")]
                naive = committed[(kind, k, "naive")]
                assert trust["goal"] == naive["goal"] == k + 1
                for motion in MOTIONS:
                    row = {"dataset": kind, "start": k, "goal": k + 1, "motion": motion}
                    row.update(result[motion])
                    row["trust_max_force"] = (
                        trust["executed"]["max_force"] if trust["status"] == "ok" else None
                    )
                    row["committed_naive_max_force"] = (
                        naive["executed"]["max_force"] if naive["executed"] else None
                    )
                    row["committed_naive_force_valid"] = (
                        naive["status"] == "ok" and naive["executed"]["force_valid"]
                    )
                    rows.append(row)
                    f.write(json.dumps(row) + "\n")
            f.flush()
            for motion in MOTIONS:
                s = summary(kind, n, rows, motion)
                summaries.append(s)
                print(json.dumps(s), flush=True)
        for s in summaries:
            f.write(json.dumps({"summary": True, **s}) + "\n")


if __name__ == "__main__":
    main()
