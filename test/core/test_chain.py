"""Chain composition (assembler_ros.core.chain)."""

import numpy as np
from scipy.spatial.transform import Rotation

from assembler_ros.core.chain import compose, decompose, plates_from_taa, plates_to_taa

REST_HEIGHT = 0.5069351  # m, NOTES.md rest height of every SP
POSE_TOL = 1e-12  # transform entries (m or unitless) after a few products
ROTVEC_TOL = 1e-12  # rad / m, TAA components after a round trip
N_STACKS = 100


def random_relative_poses(rng, n):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.6, 0.6, size=(n, 3))
    return T


def test_compose_decompose_round_trip():
    rng = np.random.default_rng(11)
    for n in rng.integers(1, 8, size=N_STACKS):
        rel = random_relative_poses(rng, n)
        base = random_relative_poses(rng, 1)[0]
        for T0 in (None, base):
            plates = compose(rel, T0)
            assert plates.shape == (n + 1, 4, 4)
            np.testing.assert_array_equal(plates[0], np.eye(4) if T0 is None else base)
            np.testing.assert_allclose(decompose(plates), rel, rtol=0, atol=POSE_TOL)
            np.testing.assert_allclose(
                compose(decompose(plates), plates[0]), plates, rtol=0, atol=POSE_TOL
            )


def test_compose_is_left_to_right_product():
    rng = np.random.default_rng(12)
    rel = random_relative_poses(rng, 4)
    plates = compose(rel)
    np.testing.assert_allclose(plates[4], rel[0] @ rel[1] @ rel[2] @ rel[3], rtol=0, atol=POSE_TOL)


def test_rest_stack_heights(config):
    plates = config.rest_plates()
    assert plates.shape == (config.num_sps + 1, 4, 4)
    for i, T in enumerate(plates):
        np.testing.assert_allclose(T[:3, :3], np.eye(3), rtol=0, atol=POSE_TOL)
        np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, i * REST_HEIGHT], rtol=0, atol=POSE_TOL)


def test_taa_round_trip():
    rng = np.random.default_rng(13)
    plates = random_relative_poses(rng, 50)
    np.testing.assert_allclose(
        plates_from_taa(plates_to_taa(plates)), plates, rtol=0, atol=POSE_TOL
    )
    taa = plates_to_taa(plates)
    assert taa.shape == (50, 6)
    assert np.all(np.linalg.norm(taa[:, 3:], axis=1) <= np.pi)
    np.testing.assert_allclose(plates_to_taa(plates_from_taa(taa)), taa, rtol=0, atol=ROTVEC_TOL)
