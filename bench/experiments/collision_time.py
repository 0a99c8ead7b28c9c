"""The collision model's cost per stack, and how close valid stacks come to themselves.

Questions: what does one ``CollisionModel.clearance`` call cost, the price of checking every
dense waypoint of a plan against a scene; and how close do valid stacks come to
themselves, which bounds the clearance_min a scene can ask for before it refuses valid
poses. The first n GEN stacks of each dataset (seed as given; valid by construction), each
checked alone and against a scene of 10 boxes around the stack (a ring 0.6-0.9 m from the
base axis, 0.1-0.3 m sides, seeded) with a ground at z = 0. Per stack: self distance,
obstacle distance, and the call times (the mean of REPEATS calls) without and with the
scene.

Run (repo root, venv): python bench/experiments/collision_time.py -n 1000 \
    --out bench/results/experiments/collision_time.jsonl.gz
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from _cli import arguments, open_out

from assembler_ros.core import datasets
from assembler_ros.core.collision import CollisionModel
from assembler_ros.core.config import load_config
from assembler_ros.core.scene import Obstacle, Scene
from assembler_ros.core.transforms import make_transform, rot_z

BOXES = 10
REPEATS = 5  # calls timed per stack and arm


def ring_of_boxes(rng: np.random.Generator) -> Scene:
    boxes = []
    for k in range(BOXES):
        angle, r = 2 * math.pi * k / BOXES, rng.uniform(0.6, 0.9)
        sides = tuple(float(s) for s in rng.uniform(0.1, 0.3, 3))
        centre = np.array([r * math.cos(angle), r * math.sin(angle), rng.uniform(0.2, 2.0)])
        boxes.append(Obstacle(f"box{k}", "box", sides, make_transform(rot_z(angle), centre)))
    return Scene(tuple(boxes), ground=0.0)


def timed(model: CollisionModel, plates: np.ndarray, scene: Scene | None):
    t0 = time.perf_counter()
    for _ in range(REPEATS):
        c = model.clearance(plates, scene)
    return c, (time.perf_counter() - t0) / REPEATS


def main() -> None:
    args = arguments(__doc__, n=1000)
    config = load_config()
    model = CollisionModel(config)
    scene = ring_of_boxes(np.random.default_rng(args.seed))
    model.clearance(config.rest_plates(), scene)  # untimed: the scene's shapes built
    rows = []
    for kind in ("uniform", "extreme", "repeated"):
        for k, (_, plates) in enumerate(datasets.generate(config, kind, args.n, args.seed)[0]):
            alone, t_alone = timed(model, plates, None)
            checked, t_scene = timed(model, plates, scene)
            rows.append(
                {
                    "dataset": kind,
                    "index": k,
                    "self_distance": alone.self_distance,
                    "self_pair": list(alone.pair),
                    "obstacle_distance": checked.obstacle_distance,
                    "time_alone": t_alone,
                    "time_scene": t_scene,
                }
            )
    with open_out(args.out) as out:
        out.write("".join(json.dumps(r) + "\n" for r in rows))
    for kind in ("uniform", "extreme", "repeated"):
        mine = [r for r in rows if r["dataset"] == kind]
        d = np.array([r["self_distance"] for r in mine])
        a, s = (1e3 * np.array([r[key] for r in mine]) for key in ("time_alone", "time_scene"))
        print(
            f"{kind}: least self distance {1e3 * d.min():.1f} mm "
            f"(p5 {1e3 * np.percentile(d, 5):.1f}); "
            f"clearance p50 / p95 {np.median(a):.2f} / {np.percentile(a, 95):.2f} ms alone, "
            f"{np.median(s):.2f} / {np.percentile(s, 95):.2f} ms with {BOXES} boxes and a ground"
        )


if __name__ == "__main__":
    main()
