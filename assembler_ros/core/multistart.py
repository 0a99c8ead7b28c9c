"""OPT from several initial stacks, and OPT over many goals on several cores.

Starts, in order: the same-SP first try ("same"), the reflected same-SP try
("same_reflected", when the goal is rotated), SIK ("sik"), then random perturbations of
the same-SP stack ("random<k>"). The best valid result wins (lowest max |force|); when
none is valid the first start's result is returned. Work runs in worker processes, each
of which builds the CasADi model once.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses

import numpy as np

from assembler_ros.core.chain import compose, decompose
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.opt import OptOptions, OptResult, OptStatus, optimise
from assembler_ros.core.same_sp import same_sp_init, same_sp_tries
from assembler_ros.core.sik import sik_init
from assembler_ros.core.transforms import make_transform, rotvec_to_matrix

RANDOM_TRANSLATION = 0.03  # m, per-SP translation perturbation of a random start
RANDOM_ROTATION = 0.15  # rad, per-SP rotation perturbation of a random start


@dataclasses.dataclass(frozen=True)
class PoseRequest:
    """One goal to optimise. init: "same" or "sik" (the first start); starts: how many
    starts in all (1 = init only); seed: for the random starts."""

    goal: np.ndarray
    init: str = "same"
    starts: int = 1
    formulation: str = "reduced"
    options: OptOptions = OptOptions()
    seed: int = 0


def initial_stacks(config: AssemblerConfig, request: PoseRequest) -> list[tuple[str, np.ndarray]]:
    """The request's starts as (name, (N + 1, 4, 4) plates), first start first."""
    chosen = same_sp_init(config, request.goal)
    other = [t for t in same_sp_tries(config, request.goal) if t.reflected != chosen.reflected]
    candidates = [("same", chosen.T_base_plate)]
    candidates += [
        ("same_reflected" if t.reflected else "same_first", t.T_base_plate) for t in other
    ]
    # SIK only where it is one of the starts taken (its spline costs a scipy import)
    if request.init == "sik":
        ordered = [("sik", sik_init(config, request.goal).T_base_plate)] + candidates
    elif request.starts > len(candidates):
        ordered = candidates + [("sik", sik_init(config, request.goal).T_base_plate)]
    else:
        ordered = candidates
    rng = np.random.default_rng(request.seed)
    k = 0
    while len(ordered) < request.starts:
        ordered.append((f"random{k}", perturb(chosen.T_base_plate, rng)))
        k += 1
    return ordered[: max(1, request.starts)]


def perturb(plates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The stack with every SP's relative pose moved by a small random rigid motion."""
    rel = decompose(plates)
    for i in range(len(rel)):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        d = make_transform(
            rotvec_to_matrix(axis * rng.uniform(0, RANDOM_ROTATION)),
            rng.uniform(-RANDOM_TRANSLATION, RANDOM_TRANSLATION, 3),
        )
        rel[i] = rel[i] @ d
    return compose(rel)


def best_of(results: list[OptResult]) -> OptResult:
    """Lowest max |force| among valid solved results (an unsolved start's stack is no
    answer, however valid); else the first result."""
    valid = [r for r in results if r.report.valid and r.status is not OptStatus.SOLVER_FAILURE]
    return min(valid, key=lambda r: r.max_force) if valid else results[0]


def solve(config: AssemblerConfig, request: PoseRequest) -> OptResult:
    """All of a request's starts, one after another; the best wins. Time is the total."""
    return _combined(
        [
            optimise(config, request.goal, plates, request.options, name, request.formulation)
            for name, plates in initial_stacks(config, request)
        ]
    )


def _combined(results: list[OptResult]) -> OptResult:
    """The best result, carrying the iterations and solve time of every start."""
    return dataclasses.replace(
        best_of(results),
        iterations=sum(r.iterations for r in results),
        solve_time=sum(r.solve_time for r in results),
    )


# --- worker processes --------------------------------------------------------

_WORKER_CONFIG: AssemblerConfig | None = None


def _init_worker(config: AssemblerConfig) -> None:
    global _WORKER_CONFIG
    _WORKER_CONFIG = config


def _start_in_worker(args: tuple[PoseRequest, str, np.ndarray]) -> OptResult:
    request, name, plates = args
    assert _WORKER_CONFIG is not None, "the pool's initializer sets the config"
    return optimise(
        _WORKER_CONFIG, request.goal, plates, request.options, name, request.formulation
    )


def solve_parallel_starts(
    config: AssemblerConfig, request: PoseRequest, workers: int
) -> OptResult:
    """One goal, its starts spread over worker processes (the multi-start of 3.4.4's remark)."""
    stacks = initial_stacks(config, request)
    if workers <= 1 or len(stacks) == 1:
        return solve(config, request)
    with cf.ProcessPoolExecutor(
        min(workers, len(stacks)), initializer=_init_worker, initargs=(config,)
    ) as pool:
        results = list(pool.map(_start_in_worker, [(request, n, p) for n, p in stacks]))
    return _combined(results)
