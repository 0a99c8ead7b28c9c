"""Table 2 "Avg % reduced" (OPT vs SIK): which reading of "average force" gives the paper's.

Question: the paper reports 34.03 / 33.85 / 37.81 % (Uniform / Extreme / Repeated); the
reduction of the mean |f| over the 24 legs gives 13.9 / 12.9 / 14.5 here and that of the
mean of the 4 per-SP max |f| 39.4 / 39.1 / 43.3. The committed rows keep only the max,
mean |f| and per-SP max per pose, so on the first n goals of each committed dataset
(1,000 stacks, seed 1, as ``bench/results/poses``) this recomputes GEN, SIK (as the poses
bench: ``sik_init``, checked against the goal) and OPT (``multistart.solve`` with one
same-SP start, as the bench's OPT row) and keeps all 24 leg forces of each (raw rows), then
reads the per-goal % reduction, averaged over the goals where both are valid, as:

- ``mean_abs``: of the mean |f| over the 24 legs (the bench's reading; a check);
- ``sp_max_mean``: of the mean of the per-SP max |f| (the bench's other reading);
- ``sp_max_ratio``: the mean over SPs of each SP's max-|f| reduction;
- ``sp_mean_ratio``: the mean over SPs of each SP's mean-|f| reduction;
- ``per_leg``: the mean over the 24 legs of (|f_SIK| - |f_OPT|) / |f_SIK|; ``per_leg_trim10``
  / ``per_leg_median``: the 10 % trimmed mean / median over the legs; ``per_leg_above10``
  ... ``per_leg_above40``: the mean over legs with |f_SIK| above 10, 15, ..., 40 % of f_max
  (a sweep: the threshold is a free dial, not a reading the paper states);
- ``rms``: of the RMS force; ``sumsq``: of the sum of squared forces (an objective with a
  squared term would lower it); ``signed_mean``: of the mean signed force;
- ``max``: of the max |f| (Table 2's "Avg max % reduced": a check, paper 57.4 / 58.51 /
  64.67);
- ``gen_mean_abs`` / ``gen_rms``: mean |f| and RMS against the GEN stack instead of SIK
  (over goals where OPT is valid; GEN always is);
- ``*_ee``: the SIK readings with SIK's end-effector misses (its violations only
  end_effector_position / rotation) counted valid.

Each is compared with the paper's within 1.96 s sqrt(1 / n + 1 / 10000) (s our sd of the
per-goal values, n our goals with both valid, 10,000 the paper's goals). The rows are
checked against the committed ones: the same goal (asserted), and the goals whose GEN, SIK or
OPT mean |f| or validity differ from the committed row are counted (OPT may stop elsewhere on a
loaded machine).

Run (repo root, venv): nice -n 19 python bench/experiments/avg_reduced_readings.py -n 300 \
    --out bench/results/experiments/avg_reduced_readings.jsonl.gz
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from _cli import arguments, open_out
from scipy.stats import trim_mean

from assembler_ros.bench import raw
from assembler_ros.bench.poses import EE_CONSTRAINTS, KINDS, PAPER_TABLE2, load_or_generate
from assembler_ros.core.config import load_config
from assembler_ros.core.evaluation import PoseReport, evaluate
from assembler_ros.core.multistart import PoseRequest, solve
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import taa_to_transform

CONFIG = load_config()
F_MAX = CONFIG.force_max
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "poses"
COMMITTED_N = 1000  # goals per dataset behind the committed rows (run.json)
PAPER_N = 10000


def pose_row(r: PoseReport) -> dict:
    return {
        "valid": bool(r.valid),
        "ee_only": bool(r.valid)
        or {v.constraint for v in r.violations if v.constraint != "leg_force"} <= EE_CONSTRAINTS,
        "leg_forces": np.asarray(r.leg_forces).tolist(),
    }


def one(job: tuple[np.ndarray, PoseReport]) -> dict:
    goal, gen = job
    sik = evaluate(CONFIG, sik_init(CONFIG, goal).T_base_plate, taa_to_transform(goal))
    opt = solve(CONFIG, PoseRequest(goal)).report
    return {"gen": pose_row(gen), "sik": pose_row(sik), "opt": pose_row(opt)}


def _rms(f: np.ndarray) -> float:
    return float(np.sqrt(np.mean(f**2)))


def _per_leg(s: np.ndarray, o: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    a, b = np.abs(s).ravel(), np.abs(o).ravel()
    r = (a - b) / a
    return r if keep is None else r[keep.ravel()]


def _mean_or_nan(a: np.ndarray) -> float:
    return float(np.mean(a)) if len(a) else float("nan")


def _ratio(measure):
    return lambda s, o: 1 - measure(o) / measure(s)


READINGS = {
    "mean_abs": _ratio(lambda f: np.mean(np.abs(f))),
    "sp_max_mean": _ratio(lambda f: np.mean(np.max(np.abs(f), axis=1))),
    "sp_max_ratio": lambda s, o: np.mean(
        1 - np.max(np.abs(o), axis=1) / np.max(np.abs(s), axis=1)
    ),
    "sp_mean_ratio": lambda s, o: np.mean(
        1 - np.mean(np.abs(o), axis=1) / np.mean(np.abs(s), axis=1)
    ),
    "per_leg": lambda s, o: np.mean(_per_leg(s, o)),
    "per_leg_trim10": lambda s, o: trim_mean(_per_leg(s, o), 0.1),
    "per_leg_median": lambda s, o: np.median(_per_leg(s, o)),
    **{
        f"per_leg_above{share}": (
            lambda s, o, share=share: _mean_or_nan(_per_leg(s, o, np.abs(s) > share / 100 * F_MAX))
        )
        for share in (10, 15, 20, 25, 30, 35, 40)
    },
    "rms": _ratio(_rms),
    "sumsq": _ratio(lambda f: np.sum(f**2)),
    "signed_mean": _ratio(np.mean),
    "max": _ratio(lambda f: np.max(np.abs(f))),
}
EE_READINGS = ("mean_abs", "sp_max_mean", "per_leg", "rms", "sumsq", "max")


def reading(rows: list[dict], name: str, ref: str, valid_key: str, paper: float) -> dict:
    """Mean of 100 x the per-goal reduction of ``name`` of OPT against ``ref`` over the goals
    where both are valid (``valid_key`` for the reference), with the paper's interval."""
    fn = READINGS[name]
    vals = []
    for r in rows:
        if not (r["opt"]["valid"] and r[ref][valid_key]):
            continue
        v = fn(np.array(r[ref]["leg_forces"]), np.array(r["opt"]["leg_forces"]))
        if np.isfinite(v):
            vals.append(100 * float(v))
    a = np.array(vals)
    if len(a) < 2:
        return {"n": len(a)}
    half = 1.96 * a.std(ddof=1) * np.sqrt(1 / len(a) + 1 / PAPER_N)
    mean = float(a.mean())
    return {
        "n": len(a),
        "mean": round(mean, 2),
        "sd": round(float(a.std(ddof=1)), 2),
        "median": round(float(np.median(a)), 2),
        "half_width": round(float(half), 2),
        "paper": paper,
        "matches": bool(abs(mean - paper) <= half),
    }


def main() -> None:
    args = arguments(__doc__, n=300)
    assert args.seed == 1 and args.n <= COMMITTED_N, "the committed run's goals: seed 1"
    committed: dict[tuple[str, int], dict] = {
        (r["dataset"], r["index"]): r for r in raw.read_rows(COMMITTED / "goals.jsonl.gz")
    }

    with ProcessPoolExecutor(2) as pool, open_out(args.out) as f:
        data = dict(zip(KINDS, pool.map(_generated, KINDS)))
        summaries = []
        for kind in KINDS:
            goals, gen = (x[: args.n] for x in data[kind])
            rows = []
            differ = {"sik": 0, "opt": 0, "gen": 0}
            for k, r in enumerate(pool.map(one, zip(goals, gen), chunksize=4)):
                c = committed[(kind, k)]
                assert np.array_equal(c["goal"], goals[k]), (kind, k)
                same = {}
                for key in differ:  # OPT can stop elsewhere on a loaded machine: count it
                    mine = float(np.mean(np.abs(r[key]["leg_forces"])))
                    same[key] = bool(
                        abs(mine - c[key]["mean_abs_force"]) < 1e-6
                        and r[key]["valid"] == c[key]["valid"]
                    )
                    differ[key] += not same[key]
                row = {"dataset": kind, "index": k, "goal": np.asarray(goals[k]).tolist(), **r}
                row["same_as_committed"] = same
                rows.append(row)
                f.write(json.dumps(row) + "\n")
            f.flush()
            paper = PAPER_TABLE2[kind]
            out = {"dataset": kind, "goals": args.n, "differ_from_committed": differ}
            out["readings"] = {}
            for name in READINGS:
                p = paper[1] if name == "max" else paper[0]
                out["readings"][name] = reading(rows, name, "sik", "valid", p)
                if name in EE_READINGS:
                    out["readings"][f"{name}_ee"] = reading(rows, name, "sik", "ee_only", p)
            for name in ("mean_abs", "rms", "sumsq", "per_leg_median"):
                out["readings"][f"gen_{name}"] = reading(rows, name, "gen", "valid", paper[0])
            summaries.append(out)
            print(json.dumps({k: v for k, v in out.items() if k != "readings"}), flush=True)
            for name, v in out["readings"].items():
                print(f"  {name:22s} {json.dumps(v)}", flush=True)
        for s in summaries:
            f.write(json.dumps({"summary": True, **s}) + "\n")


def _generated(kind: str):
    """(goals, GEN reports) of the committed run's dataset (1,000 stacks, seed 1)."""
    return load_or_generate(CONFIG, kind, COMMITTED_N, 1, None)


if __name__ == "__main__":
    main()
