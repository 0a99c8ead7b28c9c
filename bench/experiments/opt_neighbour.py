"""When does a solved close goal's optimum make a better OPT start than the same-SP stack?

Question: a caller with a close neighbour (a trajectory's waypoint, a ROM goal solved at
another payload) has that goal's optimal plates. Is OPT from them faster than from the
usual same-SP start, with the same optimum, and up to what distance? For the first n
goals of each dataset (seed 1), neighbours of several kinds: the goal's position moved by
d in a random direction ("position", POSITIONS m; d = 0 is the goal itself, which is also
rotation 0), its orientation turned by a about a random axis of the goal frame
("rotation", ANGLES rad), both at once ("both", BOTH), and the same goal under another
payload mass ("payload", PAYLOADS kg; the neighbour at the configured payload, the goal at
the other mass: ROM's repeated OPT). The neighbour is solved as ``solve(config,
PoseRequest(neighbour_goal))`` (one same-SP start); then the goal twice, from the
neighbour's optimal plates (``optimise(..., T_init=plates)``) and from the same-SP start
(``solve(config, PoseRequest(goal))``), the order alternating case by case. Per case:
solve time (OptResult.solve_time), iterations, status, max |leg force| and validity of
each; the two agree ("same") when both are valid and their max forces are within
SAME_FORCE, the neighbour start is "better" / "worse" beyond that (an invalid answer is
worse than a valid one; both invalid is neither). Cases whose neighbour is not valid (no
caller hands one over) are counted and left out of the summary.

Found (n = 40 per dataset, 120 goals, run under nice 19 beside another benchmark on 2
cores): the neighbour start is faster at the median at every level (time x0.86-0.97,
iterations p50 16-19 vs 19, fewer on 45-82 % of cases), but it moves to a worse optimum on
1.7 % of goals even from the goal's own optimum (0 mm: the same two Uniform goals, ~1.3 N
higher, at nearly every level up to 100 mm and 0.2 rad), 0.8-4.2 % at 2-100 mm and
0.02-0.5 rad, 0.8-4.2 % for both at once, and 1.7-6.7 % for payload changes of -5 to +35 kg
(better about as often). No level meets "same or better on >= 99 %" from 0 up (2, 20 and
50 mm, 0.02 and 0.05 rad and 2 mm + 0.02 rad pass with 1 worse case of 120, 0, 5 and 10 mm
fail with 2: the misses are mostly the same goals at every level, not the distance), so no
OPT takes a neighbour's plates as its start, and ROM's payload sweep keeps its same-SP
starts. A plates-only start does not warm IPOPT (its barrier starts over): carrying the
neighbour's multipliers, as the trust region's steps do, is the next thing to measure.

Run (repo root, venv; plain priority when the machine is free, -n 100):
nice -n 19 python bench/experiments/opt_neighbour.py -n 40 \
    --out bench/results/experiments/opt_neighbour.jsonl.gz
"""

from __future__ import annotations

import json

import numpy as np
from _cli import arguments, open_out

from assembler_ros.core import datasets
from assembler_ros.core.config import load_config
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.opt import OptResult, OptStatus, optimise
from assembler_ros.core.transforms import matrix_to_rotvec, rotvec_to_matrix

SAME_FORCE = 1e-3  # N
RULE_SHARE = 0.99  # same or better on at least this share of cases
POSITIONS = (0.0, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)  # m
ANGLES = (0.02, 0.05, 0.1, 0.2, 0.5)  # rad
BOTH = ((0.002, 0.02), (0.005, 0.05), (0.01, 0.1), (0.02, 0.2))  # (m, rad)
PAYLOADS = (0.0, 2.5, 7.5, 10.0, 20.0, 40.0)  # kg, the goal's; the neighbour's is configured
REST_GOAL = np.array([0.0, 0.0, 2.0277404, 0.0, 0.0, 0.0])


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def moved(goal: np.ndarray, d: float, a: float, rng: np.random.Generator) -> np.ndarray:
    """The goal's position moved by d m, its orientation turned by a rad (goal frame)."""
    out = goal.copy()
    out[:3] += d * unit(rng)
    if a > 0:
        out[3:] = matrix_to_rotvec(rotvec_to_matrix(goal[3:]) @ rotvec_to_matrix(a * unit(rng)))
    return out


def record(r: OptResult) -> dict:
    return {
        "time": r.solve_time,
        "iterations": r.iterations,
        "status": r.status.value,
        "valid": bool(r.report.valid and r.status is not OptStatus.SOLVER_FAILURE),
        "max_force": float(r.max_force),
    }


def compare(nb: dict, same: dict) -> str:
    """ "same", "better", "worse" or "neither" (both invalid) for the neighbour start."""
    if nb["valid"] and same["valid"]:
        gap = nb["max_force"] - same["max_force"]
        return "same" if abs(gap) <= SAME_FORCE else ("better" if gap < 0 else "worse")
    if nb["valid"] != same["valid"]:
        return "better" if nb["valid"] else "worse"
    return "neither"


def cases() -> list[tuple[str, float, float, float | None]]:
    """(kind, d m, a rad, goal payload kg or None for the configured one)."""
    out: list[tuple[str, float, float, float | None]] = [
        ("position", d, 0.0, None) for d in POSITIONS
    ]
    out += [("rotation", 0.0, a, None) for a in ANGLES]
    out += [("both", d, a, None) for d, a in BOTH]
    out += [("payload", 0.0, 0.0, m) for m in PAYLOADS]
    return out


def level(kind: str, d: float, a: float, m: float | None, configured: float) -> str:
    if kind == "position":
        return f"{1e3 * d:g} mm"
    if kind == "rotation":
        return f"{a:g} rad"
    if kind == "both":
        return f"{1e3 * d:g} mm + {a:g} rad"
    assert m is not None
    return f"{m - configured:+g} kg"


def main() -> None:
    args = arguments(__doc__, n=100)
    config = load_config()
    payload_configs = {m: config.replace(payload_mass=m) for m in PAYLOADS}
    for c in (config, *payload_configs.values()):
        solve(c, PoseRequest(REST_GOAL))  # untimed warm-up: builds each model
    rng = np.random.default_rng(args.seed)
    rows = []
    k_case = 0
    for kind_ds in ("uniform", "extreme", "repeated"):
        for k, (goal, _) in enumerate(datasets.generate(config, kind_ds, args.n, args.seed)[0]):
            goal = np.asarray(goal, dtype=float)
            for kind, d, a, m in cases():
                target = config if m is None else payload_configs[m]
                nb_goal = moved(goal, d, a, rng)
                nb = solve(config, PoseRequest(nb_goal))
                res: dict[str, dict] = {}
                order = ("neighbour", "same") if k_case % 2 == 0 else ("same", "neighbour")
                for name in order:
                    if name == "neighbour":
                        r = optimise(target, goal, nb.report.T_base_plate, start="neighbour")
                    else:
                        r = solve(target, PoseRequest(goal))
                    res[name] = record(r)
                k_case += 1
                rows.append(
                    {
                        "dataset": kind_ds,
                        "index": k,
                        "kind": kind,
                        "level": level(kind, d, a, m, config.payload_mass),
                        "distance": d,
                        "angle": a,
                        "payload": config.payload_mass if m is None else m,
                        "neighbour_solve": record(nb),
                        "neighbour_start": res["neighbour"],
                        "same_sp": res["same"],
                        "outcome": compare(res["neighbour"], res["same"]),
                    }
                )
    with open_out(args.out) as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))
    summarise(rows)


def summarise(rows: list[dict]) -> None:
    levels: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        levels.setdefault((r["kind"], r["level"]), []).append(r)
    print(
        "kind | level | cases (neighbour valid / all) | time ratio p50 (per case) | "
        "p50 ms nb / same | iterations p50 nb / same | same | better | worse | neither | rule"
    )
    for (kind, lev), group in levels.items():
        ok = [r for r in group if r["neighbour_solve"]["valid"]]
        if not ok:
            print(f"{kind} | {lev} | 0 / {len(group)}")
            continue
        t_nb = np.array([r["neighbour_start"]["time"] for r in ok])
        t_same = np.array([r["same_sp"]["time"] for r in ok])
        it_nb = np.array([r["neighbour_start"]["iterations"] for r in ok])
        it_same = np.array([r["same_sp"]["iterations"] for r in ok])
        share = {o: np.mean([r["outcome"] == o for r in ok]) for o in OUTCOMES}
        ratio = float(np.median(t_nb / t_same))
        holds = ratio < 1 and share["worse"] <= 1 - RULE_SHARE
        print(
            f"{kind} | {lev} | {len(ok)} / {len(group)} | x{ratio:.2f} | "
            f"{1e3 * np.median(t_nb):.1f} / {1e3 * np.median(t_same):.1f} | "
            f"{np.median(it_nb):g} / {np.median(it_same):g} | "
            + " | ".join(f"{share[o]:.1%}" for o in OUTCOMES)
            + f" | {'yes' if holds else 'no'}"
        )


OUTCOMES = ("same", "better", "worse", "neither")


if __name__ == "__main__":
    main()
