"""Shared fixtures for the core (pure numpy) tests.

- ``config``: the packaged default configuration (config/assembler.yaml).
- ``random_valid_stack``: a factory ``make(rng, config=None) -> (N + 1, 4, 4)``
  drawing kinematically valid stacks near the rest pose.
"""

import numpy as np
import pytest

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
