"""Compiled NLP libraries (assembler_ros.core.compiled): the interpreter's answers, one
library per robot description, and the interpreter with one warning when none can be built.

Every test shares one temporary cache, so each library compiles once (~20 s for OPT's
reduced model on a loaded 2-core machine); the models are rebuilt around each test, so
none keeps solvers made in another test's mode.
"""

import logging
import shutil

import numpy as np
import pytest

from assembler_ros.core import compiled, datasets, fk_n1, multistart, opt
from assembler_ros.core.kinematics import leg_lengths
from assembler_ros.core.multistart import PoseRequest

N_GOALS = 20
DATASET_SEED = 1
FORCE_TOL = 1e-6  # N: compiled vs interpreted leg forces
MOTOR_MASS_CHANGE = 0.5  # kg: another description, baked into the expressions
PAYLOAD_MASS = 6.0  # kg: another payload, a parameter of the NLP


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        path = tmp_path_factory.mktemp("casadi")
        mp.setenv(compiled.CACHE_ENV, str(path))
        yield path


@pytest.fixture(autouse=True)
def fresh_models(cache, monkeypatch):
    monkeypatch.setenv(compiled.COMPILE_ENV, "1")
    opt.reduced_model.cache_clear()
    yield
    opt.reduced_model.cache_clear()


# the tests that build a library need a C compiler; the fallback test makes its own absence
needs_compiler = pytest.mark.skipif(
    compiled.compiler() is None, reason="no C compiler (gcc, cc) on PATH: nothing to compile"
)


def libraries_since(count):
    return compiled.libraries()[count:]


@needs_compiler
@pytest.mark.slow  # compiles OPT's reduced model (~20 s) unless cached
def test_compiled_gives_the_interpreters_answers(config, cache, monkeypatch):
    goals = [goal for goal, _ in datasets.generate(config, "uniform", N_GOALS, DATASET_SEED)[0]]

    def solve_all(mode):
        monkeypatch.setenv(compiled.COMPILE_ENV, mode)
        opt.reduced_model.cache_clear()
        count = len(compiled.libraries())
        results = [multistart.solve(config, PoseRequest(goal)) for goal in goals]
        return results, libraries_since(count)

    interpreted, none = solve_all("0")
    assert none == []
    built, loaded = solve_all("1")
    assert set(loaded) == {compiled.library_path("opt_reduced", opt.reduced_model(config).nlp)}
    assert all(path.parent == cache and path.is_file() for path in loaded)
    for a, b in zip(interpreted, built):
        assert b.status is a.status
        assert b.max_force == pytest.approx(a.max_force, abs=FORCE_TOL)
        np.testing.assert_allclose(
            b.report.leg_forces, a.report.leg_forces, rtol=0, atol=FORCE_TOL
        )


@needs_compiler
@pytest.mark.slow  # compiles OPT's reduced model (~20 s) unless cached
def test_a_cached_library_is_loaded_not_rebuilt(config, cache, monkeypatch):
    opt.ReducedModel(config).solver(500)  # built here unless the test above did
    before = {path: path.stat().st_mtime_ns for path in cache.glob("*.so")}

    def no_build(*args):
        raise AssertionError("rebuilt a cached library")

    monkeypatch.setattr(compiled, "_build", no_build)
    count = len(compiled.libraries())
    opt.ReducedModel(config).solver(125)  # another k: the same library
    assert len(libraries_since(count)) == 1
    assert {path: path.stat().st_mtime_ns for path in cache.glob("*.so")} == before


@needs_compiler
@pytest.mark.slow  # compiles OPT's reduced model (~20 s) unless cached
def test_another_description_gets_its_own_library(config, cache):
    base = opt.ReducedModel(config)
    base.solver(500)
    before = set(cache.glob("*.so"))
    # A payload enters as a parameter: the packaged description's library serves it.
    assert compiled.key(opt.ReducedModel(config.replace(payload_mass=PAYLOAD_MASS)).nlp) == (
        compiled.key(base.nlp)
    )
    heavier = config.replace(motor_mass=config.motor_mass + MOTOR_MASS_CHANGE)
    model = opt.ReducedModel(heavier)
    assert compiled.key(model.nlp) != compiled.key(base.nlp)
    count = len(compiled.libraries())
    model.solver(500)
    built = compiled.library_path("opt_reduced", model.nlp)
    assert set(cache.glob("*.so")) == before | {built}
    assert libraries_since(count) == [built]
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no build left behind


def test_the_key_follows_the_flags_and_the_casadi_version(config, monkeypatch):
    nlp = opt.reduced_model(config).nlp
    plain = compiled.key(nlp)
    assert compiled.key(opt.ReducedModel(config).nlp) == plain  # the same expressions rebuilt
    with monkeypatch.context() as mp:
        mp.setattr(compiled, "FLAGS", (*compiled.FLAGS, "-ffast-math"))
        assert compiled.key(nlp) != plain
    with monkeypatch.context() as mp:
        mp.setattr(compiled.ca.CasadiMeta, "version", lambda: "0.0.0")
        assert compiled.key(nlp) != plain


def warnings_of(caplog):
    return [
        r for r in caplog.records if r.name == compiled.__name__ and r.levelno == logging.WARNING
    ]


def test_no_compiler_means_the_interpreter_and_one_warning(config, cache, monkeypatch, caplog):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setattr(compiled, "_warned", False)
    caplog.set_level(logging.WARNING, logger=compiled.__name__)
    count = len(compiled.libraries())
    goal = datasets.generate(config, "uniform", 1, DATASET_SEED)[0][0][0]
    result = multistart.solve(config, PoseRequest(goal))  # builds solvers for several k
    fk_n1.N1Model(config.sp(0))  # and another NLP
    assert result.report.valid and result.solver_status == "Solve_Succeeded"
    assert libraries_since(count) == []
    assert compiled.unavailable() == "no C compiler (gcc, cc) on PATH"
    (warning,) = warnings_of(caplog)
    assert "interpreter" in warning.getMessage() and "no C compiler" in warning.getMessage()


def test_a_failed_build_means_the_interpreter_and_no_file(config, cache, monkeypatch, caplog):
    monkeypatch.setattr(compiled, "FLAGS", (*compiled.FLAGS, "--no-such-flag"))
    monkeypatch.setattr(compiled, "_warned", False)
    caplog.set_level(logging.WARNING, logger=compiled.__name__)
    builds = []
    build = compiled._build
    monkeypatch.setattr(compiled, "_build", lambda *args: builds.append(1) or build(*args))
    before = set(cache.iterdir())
    count = len(compiled.libraries())
    sp = config.sp(0)
    model = fk_n1.N1Model(sp)  # small: its C is generated in a fraction of a second
    fk_n1.N1Model(sp)  # the same NLP: not tried again in this process
    assert len(builds) == 1
    assert libraries_since(count) == []
    assert set(cache.iterdir()) == before
    (warning,) = warnings_of(caplog)
    assert "interpreter" in warning.getMessage() and "failed" in warning.getMessage()
    T_rest = config.rest_plates()[1]  # SP 0's top plate, base frame = its bottom frame
    fit = model.solve(sp, leg_lengths(sp, T_rest), T_rest)  # the interpreter's solver runs
    assert fit.ok and fit.residual < fk_n1.N1_TOL
