"""Fixtures shared by the test folders (core, can, driver, sim, nodes, bench, system).

- ``config``: the packaged default configuration (config/assembler.yaml).
- ``random_valid_stack``: a factory ``make(rng, config=None) -> (N + 1, 4, 4)``
  drawing kinematically valid stacks near the rest pose.
- ``leak_check``: no thread or python-can virtual channel outlives the test.
- ``wait_until``: poll a predicate with a bounded wait that names what it waited for.
- ``leg_motion``: a linear two-point leg trajectory between two (24,) length sets.
"""

import os

import numpy as np
import pytest

# The suite solves on CasADi's interpreter: compiled libraries would be built (10-20 s
# each) for every robot description a test makes up. test/core/test_compiled.py turns
# compiling on for its own tests; subprocesses (nodes, the CLI) inherit the setting.
os.environ.setdefault("ASSEMBLER_CASADI_COMPILE", "0")

from assembler_ros.core.chain import compose
from assembler_ros.core.config import load_config
from assembler_ros.core.kinematics import kinematic_violations
from assembler_ros.core.transforms import rotvec_to_matrix, taa_to_transform

# Per-SP perturbation around the rest pose used for "random valid poses".
RANDOM_TRANSLATION = 0.03  # m, each component uniform in +-this
RANDOM_ROTATION = 0.15  # rad, rotation angle uniform in [0, this], random axis
RANDOM_TRIES = 100  # draws before giving up on a valid stack


@pytest.fixture(scope="session")
def config():
    return load_config()


def random_rotvec(rng, max_angle):
    """A rotation vector with a uniformly random axis and angle in [0, max_angle]."""
    axis = rng.normal(size=3)
    return axis / np.linalg.norm(axis) * rng.uniform(0.0, max_angle)


def random_rotation(rng, max_angle=np.pi):
    return rotvec_to_matrix(random_rotvec(rng, max_angle))


def make_random_valid_stack(rng, config):
    """Compose random small per-SP relative poses around rest; keep the first valid one."""
    rest = taa_to_transform(config.rest_pose)
    for _ in range(RANDOM_TRIES):
        rel = []
        for _ in range(config.num_sps):
            d = np.eye(4)
            d[:3, :3] = random_rotation(rng, RANDOM_ROTATION)
            d[:3, 3] = rng.uniform(-RANDOM_TRANSLATION, RANDOM_TRANSLATION, size=3)
            rel.append(rest @ d)
        plates = compose(np.array(rel))
        if kinematic_violations(config, plates) == []:
            return plates
    raise RuntimeError(f"no valid random stack in {RANDOM_TRIES} draws")


@pytest.fixture
def random_valid_stack(config):
    """Factory: ``random_valid_stack(rng)`` or ``random_valid_stack(rng, other_config)``."""

    def make(rng, cfg=None):
        return make_random_valid_stack(rng, config if cfg is None else cfg)

    return make


# --- leg bus tests (driver, simulator, nodes): bounded waits and a leak check ----------


@pytest.fixture
def leak_check():
    """Fail a test that leaves threads running or python-can virtual channels open
    (python-can's own tests check buses the same way)."""
    import threading
    import time

    import can.interfaces.virtual as virtual

    threads, channels = set(threading.enumerate()), set(virtual.channels)
    yield
    deadline = time.monotonic() + 2.0
    while True:
        extra = [t.name for t in threading.enumerate() if t not in threads and t.is_alive()]
        opened = sorted(set(virtual.channels) - channels)
        if (not extra and not opened) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not extra, f"threads left running: {extra}"
    assert not opened, f"virtual CAN channels left open: {opened}"


@pytest.fixture(scope="session")
def wait_until():
    """``wait_until(predicate, timeout, what)``: poll every 10 ms; fail naming ``what``
    after ``timeout`` s. Returns the predicate's last (truthy) value."""
    import time

    def wait(predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.01)

    return wait


@pytest.fixture
def leg_motion():
    """``leg_motion(start, goal, velocity_max, fraction=0.6)`` -> (duration s, points):
    a linear two-point trajectory (driver.trajectory.TrajectoryPoint, flat leg order)
    from ``start`` to ``goal`` (24,) m whose speed is ``fraction`` of velocity_max."""
    from assembler_ros.driver.trajectory import TrajectoryPoint

    def make(start, goal, velocity_max, fraction=0.6):
        start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
        duration = max(float(np.max(np.abs(goal - start))) / (fraction * velocity_max), 0.1)
        return duration, [
            TrajectoryPoint(0.0, start.tolist()),
            TrajectoryPoint(duration, goal.tolist()),
        ]

    return make
