"""Pose datasets (assembler_ros.core.datasets, NOTES.md "Datasets")."""

import math

import numpy as np
import pytest

from assembler_ros.core.chain import decompose
from assembler_ros.core.datasets import EXTREME_MIN_ROTATION, Kind, generate
from assembler_ros.core.kinematics import kinematic_violations
from assembler_ros.core.transforms import rotation_angle, transform_to_taa

N_STACKS = 20  # stacks per generated dataset
SEED = 2024
OTHER_SEED = 7
SHARED_REL_TOL = 1e-12  # relative to max(1, |p|): Repeated SP poses recovered by decompose
MIN_ROTATION = math.radians(30.0)  # NOTES.md: Extreme keeps rotations of at least 30 deg
SP_REASONS = ("fk_failed", "home", "rotation_below_30deg")  # plus "invalid:<constraint>"
STACK_PREFIX = "stack_invalid:"
KINDS = [Kind.UNIFORM, Kind.EXTREME, Kind.REPEATED]


class FakeProgress:
    """Records what generate() does with a progress bar."""

    def __init__(self, total, desc):
        self.total, self.desc, self.count, self.updates, self.closed = total, desc, 0, [], False

    def update(self, k):
        assert not self.closed
        self.updates.append(k)
        self.count += k

    def close(self):
        self.closed = True


@pytest.fixture(scope="module")
def datasets(config):
    """kind -> (stacks, summary, progress bars), generated once with SEED and a fake bar."""
    out = {}
    for kind in KINDS:
        bars = []

        def factory(total, desc, *, bars=bars):  # this kind's list, not the last one's
            bar = FakeProgress(total, desc)
            bars.append(bar)
            return bar

        stacks, summary = generate(config, kind, N_STACKS, SEED, progress_factory=factory)
        out[kind] = (stacks, summary, bars)
    return out


def as_arrays(stacks):
    return np.array([g for g, _ in stacks]), np.array([p for _, p in stacks])


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.value)
def test_size_validity_and_goal(config, datasets, kind):
    stacks, summary, _ = datasets[kind]
    assert len(stacks) == N_STACKS
    assert summary.stacks == N_STACKS and summary.kind is kind and summary.seed == SEED
    for goal, plates in stacks:
        assert plates.shape == (config.num_sps + 1, 4, 4)
        assert kinematic_violations(config, plates) == []
        assert goal.shape == (6,)
        np.testing.assert_array_equal(goal, transform_to_taa(plates[-1]))


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.value)
def test_deterministic_per_seed(config, datasets, kind):
    goals, plates = as_arrays(datasets[kind][0])
    # Same seed, no progress bar: identical arrays (the bar does not touch the RNG).
    again_goals, again_plates = as_arrays(generate(config, kind, N_STACKS, SEED)[0])
    np.testing.assert_array_equal(again_goals, goals)
    np.testing.assert_array_equal(again_plates, plates)
    other_goals, other_plates = as_arrays(generate(config, kind, N_STACKS, OTHER_SEED)[0])
    assert other_plates.shape == plates.shape
    assert not np.array_equal(other_plates, plates)
    assert not np.any(
        np.all(np.isclose(other_goals[:, None], goals[None]), axis=2)
    )  # no goal repeats


@pytest.mark.parametrize("kind", [Kind.EXTREME, Kind.REPEATED], ids=lambda k: k.value)
def test_extreme_rotations(datasets, kind):
    assert EXTREME_MIN_ROTATION == pytest.approx(MIN_ROTATION)
    for _, plates in datasets[kind][0]:
        for T in decompose(plates):
            assert rotation_angle(T[:3, :3]) >= MIN_ROTATION


def test_uniform_includes_small_rotations(datasets):
    """Uniform is not filtered by rotation: with 80 SP poses some turn less than 30 deg."""
    angles = [
        rotation_angle(T[:3, :3])
        for _, plates in datasets[Kind.UNIFORM][0]
        for T in decompose(plates)
    ]
    assert min(angles) < MIN_ROTATION


def test_repeated_stacks_share_one_sp_pose(datasets):
    for _, plates in datasets[Kind.REPEATED][0]:
        rel = decompose(plates)
        scale = max(1.0, float(np.abs(rel[0][:3, 3]).max()))
        for T in rel[1:]:
            assert np.abs(T - rel[0]).max() < SHARED_REL_TOL * scale


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.value)
def test_summary_counts_add_up(datasets, kind):
    _, summary, _ = datasets[kind]
    rejected = summary.rejected
    sp_level = {k: v for k, v in rejected.items() if not k.startswith(STACK_PREFIX)}
    stack_level = {k: v for k, v in rejected.items() if k.startswith(STACK_PREFIX)}
    for reason in sp_level:
        assert reason in SP_REASONS or reason.startswith("invalid:"), reason
    if kind is Kind.UNIFORM:
        assert "rotation_below_30deg" not in rejected
    assert all(v > 0 for v in rejected.values())
    assert summary.sp_poses == N_STACKS
    assert summary.sp_candidates == summary.sp_poses + sum(sp_level.values())
    assert summary.stack_candidates == summary.stacks + sum(stack_level.values())
    assert summary.seconds >= 0
    assert str(N_STACKS) in summary.describe()


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.value)
def test_progress_factory_is_driven_to_totals(datasets, kind):
    _, summary, bars = datasets[kind]
    assert len(bars) == 2  # one for the SP pool, one for the stacks
    for bar in bars:
        assert bar.total == N_STACKS
        assert bar.count == bar.total
        assert all(k > 0 for k in bar.updates)
        assert bar.closed
        assert kind.value in bar.desc
    assert bars[0].desc != bars[1].desc


def test_string_kind_is_accepted(config, datasets):
    stacks, _ = generate(config, "uniform", N_STACKS, SEED)
    np.testing.assert_array_equal(as_arrays(stacks)[1], as_arrays(datasets[Kind.UNIFORM][0])[1])


@pytest.mark.parametrize("n", [0, -3])
def test_empty_dataset_is_an_error(config, n):
    with pytest.raises(ValueError):
        generate(config, Kind.UNIFORM, n, SEED)


def test_unknown_kind_is_an_error(config):
    with pytest.raises(ValueError):
        generate(config, "gaussian", N_STACKS, SEED)
