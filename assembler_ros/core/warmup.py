"""Every compiled NLP library an Assembler needs, built before its first solve.

A library is built the first time a solver of its NLP is asked for (:mod:`compiled`),
which makes that first OPT or trajectory plan wait for the compiler; ``assembler warmup``
pays that once, up front. Its own module: it reaches every optimiser, and
:mod:`compiled` sits below them all.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path
from typing import Callable

from assembler_ros.core import compiled, fk_n1, opt, opt_literal, trust_region
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.formulation import OptOptions


def warmup(config: AssemblerConfig) -> list[Path]:
    """Build, or find in the cache, the library of every NLP ``config`` solves: OPT's
    reduced and literal models, the trust-region step problem and N1 of each SP.

    Fresh models, not the per-process cached ones, so each asks :mod:`compiled` for its
    library. IPOPT's iteration limit is a load-time option, so the one library of a model
    serves every k the refinement scheme runs. Progress goes to stderr.

    Returns:
        The libraries, each once, in build order; [] when solvers run on the interpreter
        (:func:`compiled.unavailable` says why).
    """
    if compiled.unavailable() is not None:
        return []
    options = OptOptions()
    k = min(options.refine_every, options.max_iterations)
    jobs: list[tuple[str, Callable[[], object]]] = [
        ("OPT reduced model", lambda: opt.ReducedModel(config).solver(k)),
        ("OPT literal model", lambda: opt_literal.LiteralModel(config).solver(k)),
        ("trust-region step problem", lambda: trust_region.StepModel(config)),
    ]
    jobs += [
        (f"N1 forward kinematics of SP {i}", functools.partial(fk_n1.N1Model, sp))
        for i, sp in enumerate(config.sps)
    ]
    first = len(compiled.libraries())
    for label, build in jobs:
        print(f"warmup: {label} ...", end="", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        build()
        print(f" {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return list(dict.fromkeys(compiled.libraries()[first:]))
