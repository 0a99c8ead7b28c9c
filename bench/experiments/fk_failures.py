"""Datasets: are the leg-length draws our FK rejects really without a pose?

Question: half of the uniform leg-length draws of Section 5.1 fail our FK (Newton from the
rest pose, then Levenberg-Marquardt). If a more persistent solver found poses for them,
our SP pose pool (and so GEN's forces in Table 1) would be biased towards small motions.
For the first ``failures`` failing draws (seed 5), FK is retried from ``starts`` random
starts (position N(0, 0.08) m sideways and N(0.48, 0.05) m up, rotation vector
N(0, 0.4) rad); counts the draws that any start solves, and of those the valid poses.

Run (repo root, venv): python bench/experiments/fk_failures.py \
    --out bench/results/experiments/fk_failures.jsonl
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from assembler_ros.core.config import load_config
from assembler_ros.core.fk import forward_kinematics
from assembler_ros.core.kinematics import VALIDITY_TOL, sp_margins
from assembler_ros.core.transforms import taa_to_transform


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--failures", type=int, default=300)
    ap.add_argument("--starts", type=int, default=30)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    config = load_config()
    sp = config.sp(0)
    rng = np.random.default_rng(args.seed)
    draws = failures = solved = valid = 0
    while failures < args.failures:
        lengths = rng.uniform(config.length_min, config.length_max, 6)
        draws += 1
        if forward_kinematics(sp, lengths).ok:
            continue
        failures += 1
        for _ in range(args.starts):
            taa = np.r_[rng.normal(0, 0.08, 2), rng.normal(0.48, 0.05), rng.normal(0, 0.4, 3)]
            fk = forward_kinematics(sp, lengths, taa_to_transform(taa))
            if fk.ok and fk.T_bottom_top[2, 3] > 0:  # a pose above the base: the right branch
                solved += 1
                margins = sp_margins(sp, fk.T_bottom_top).values()
                valid += all(np.all(m >= -VALIDITY_TOL) for m in margins)
                break
    row = {
        "draws": draws,
        "fk_failures": failures,
        "random_starts_each": args.starts,
        "solved_from_a_random_start": solved,
        "of_which_valid": valid,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(row) + "\n")
    print(json.dumps(row))


if __name__ == "__main__":
    main()
