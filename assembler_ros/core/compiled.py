"""IPOPT solvers on compiled NLP functions, cached on disk.

What is cached: for each NLP (an SX dict x, p, f, g), the C code of every function IPOPT
evaluates (CasADi's oracle ``nlp`` and its ``nlp_f``, ``nlp_g``, ``nlp_grad_f``,
``nlp_jac_g``, ``nlp_hess_l``, ``nlp_grad``: what ``Function.generate_dependencies``
writes), compiled by ``gcc -O1 -shared -fPIC`` (else ``cc``) into one shared library
that ``ca.nlpsol(name, "ipopt", library, opts)`` loads in place of the expressions, so
the derivatives run as machine code instead of on CasADi's SX virtual machine. IPOPT's
options are given at load time, not compiled in: every ``max_iter`` (and tolerance) of
one NLP shares its library.

The key: a SHA-256 of the serialized function (x, p) -> (f, g), the CasADi version, the
compiler flags and the machine type; the file is ``<name>-<key>.so``. Every number of
the robot description that the expressions bake in (geometry, masses, gravity, limits)
is in the serialized function, so another description gets another key and a build of
its own, never a stale library; what enters as a parameter (the goal, the payload)
does not change the key.

Where: ``$ASSEMBLER_CACHE_DIR``, default ``~/.cache/assembler_ros/casadi``. A build
writes to a temporary directory inside the cache directory and renames the library into
place (``os.replace``), so processes building the same library at once each leave a
whole file and a reader never sees half of one. Delete the directory to reclaim the
space; nothing else cleans it. A library is built when a solver of its NLP is first asked
for (so the first OPT or trajectory plan for a new description waits ~10-20 s per
library); ``assembler warmup`` (:mod:`warmup`) builds them all ahead.

The fallback: with ``ASSEMBLER_CASADI_COMPILE=0`` the solvers run on CasADi's
interpreter; so they do, with one warning logged per process saying why, when no C
compiler is on PATH or a build or load fails (a failed library is not tried again in
that process). Same IPOPT options either way, and the same answers to rounding
(test/core/test_compiled.py: 1e-6 N).
"""

from __future__ import annotations

import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

from assembler_ros.core._casadi import ca

CACHE_ENV = "ASSEMBLER_CACHE_DIR"
COMPILE_ENV = "ASSEMBLER_CASADI_COMPILE"  # "0": always the interpreter
DEFAULT_CACHE = Path("~/.cache/assembler_ros/casadi")
COMPILERS = ("gcc", "cc")  # the first one on PATH builds
# -O1: optimised code for a build of ~10-20 s per OPT or trust-region library; gcc's time
# on these long straight-line functions grows with the optimisation level
FLAGS = ("-O1", "-shared", "-fPIC")
LIBS = ("-lm",)  # the generated code calls libm (sqrt, sin, ...)
BUILD_TIMEOUT = 900.0  # s: the largest library here built in ~22 s on a loaded 2-core machine

log = logging.getLogger(__name__)

_warned = False  # the fallback warning is logged once per process
_failed: dict[Path, str] = {}  # libraries that did not build or load here: why; not retried
_loaded: list[Path] = []  # libraries loaded by this process, in order (warmup reports them)


def cache_dir() -> Path:
    # absolute: CasADi loads a library by this path, from whatever the working directory is
    return Path(os.environ.get(CACHE_ENV) or DEFAULT_CACHE).expanduser().absolute()


def compiler() -> str | None:
    """The C compiler that builds the libraries, None when there is none on PATH."""
    for name in COMPILERS:
        path = shutil.which(name)
        if path is not None:
            return path
    return None


def enabled() -> bool:
    """Compiling is wanted (the default), unless ``ASSEMBLER_CASADI_COMPILE=0``."""
    return os.environ.get(COMPILE_ENV, "1") != "0"


def unavailable() -> str | None:
    """Why solvers run on the interpreter in this process, None when they are compiled."""
    if not enabled():
        return f"{COMPILE_ENV}=0"
    if compiler() is None:
        return f"no C compiler ({', '.join(COMPILERS)}) on PATH"
    return None


def key(nlp: dict) -> str:
    """The cache key of an NLP (hex SHA-256); see the module docstring."""
    h = hashlib.sha256()
    expression = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize()
    version = ca.CasadiMeta.version()  # of the library that generates the code
    for part in (expression, version, " ".join(FLAGS + LIBS), platform.machine()):
        h.update(part.encode())
        h.update(b"\0")  # so no two different part lists hash the same bytes
    return h.hexdigest()


def library_path(name: str, nlp: dict) -> Path:
    return cache_dir() / f"{name}-{key(nlp)}.so"


def libraries() -> list[Path]:
    """The cached libraries this process has loaded, in load order (repeats included)."""
    return list(_loaded)


def failures() -> dict[Path, str]:
    """The libraries that did not build or load in this process, and why."""
    return dict(_failed)


def nlpsol(name: str, nlp: dict, opts: dict) -> ca.Function:
    """``ca.nlpsol(name, "ipopt", nlp, opts)``, on the NLP's compiled library when it can
    be (built first if it is not cached), else on the interpreter."""
    if not enabled():
        return ca.nlpsol(name, "ipopt", nlp, opts)
    cc = compiler()
    if cc is None:
        _fall_back(str(unavailable()))
        return ca.nlpsol(name, "ipopt", nlp, opts)
    path = library_path(name, nlp)
    if path not in _failed:
        try:
            if not path.exists():
                _build(name, nlp, opts, path, cc)
            solver = ca.nlpsol(name, "ipopt", str(path), opts)
        except _BuildError as e:
            _failed[path] = str(e)
        except (OSError, RuntimeError) as e:  # cache not writable, library not loadable
            _failed[path] = f"{path}: {_first_line(str(e))}"
        else:
            _loaded.append(path)
            return solver
    _fall_back(_failed[path])
    return ca.nlpsol(name, "ipopt", nlp, opts)


class _BuildError(Exception):
    pass


def _build(name: str, nlp: dict, opts: dict, path: Path, cc: str) -> None:
    """Generate the library of ``nlp`` and compile it with ``cc`` to ``path``, atomically."""
    log.info("compiling the %s NLP to %s (once per robot description)", name, path)
    # The solver creates the derivative functions IPOPT calls; generate them as
    # generate_dependencies does, through a CodeGenerator because that one writes to a
    # directory of our choosing (generate_dependencies writes to the working directory).
    solver = ca.nlpsol(name, "ipopt", nlp, opts)
    generator = ca.CodeGenerator(f"{name}.c", {})
    generator.add(solver.oracle())
    for function in solver.get_function():
        generator.add(solver.get_function(function))
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=path.parent) as tmp:
        source = generator.generate(tmp + os.sep)
        built = Path(tmp) / path.name
        try:
            done = subprocess.run(
                [cc, *FLAGS, source, "-o", str(built), *LIBS],
                capture_output=True,
                text=True,
                timeout=BUILD_TIMEOUT,
            )
        except subprocess.TimeoutExpired:
            raise _BuildError(f"{cc} took over {BUILD_TIMEOUT:g} s on {name}") from None
        if done.returncode != 0:
            raise _BuildError(
                f"{cc} failed on {name} (exit {done.returncode}): {_first_line(done.stderr)}"
            )
        os.replace(built, path)  # same file system: the whole library appears at once


def _fall_back(why: str) -> None:
    global _warned
    if _warned:
        log.debug("CasADi NLPs run on the interpreter, not compiled: %s", why)
        return
    _warned = True
    log.warning("CasADi NLPs run on the interpreter, not compiled: %s", why)


def _first_line(text: str) -> str:
    return next((line.strip() for line in text.splitlines() if line.strip()), "no message")
