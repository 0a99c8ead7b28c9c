"""Joint-state recordings (core.recording): records to arrays in flat leg order, and errors
that name the line."""

import numpy as np
import pytest

from assembler_ros.core.joints import joint_names
from assembler_ros.core.recording import RecordingError, parse_recording

N_SPS = 4
NAMES = joint_names(N_SPS)


def _record(t, shift=0.0, names=None):
    lengths = 0.4 + 0.001 * np.arange(24) + shift
    forces = 10.0 * np.arange(24) + shift
    rec = {"t": t, "position": lengths.tolist(), "effort": forces.tolist()}
    if names is not None:
        order = [NAMES.index(n) for n in names]
        rec.update(name=names, position=lengths[order].tolist(), effort=forces[order].tolist())
    return rec


def test_records_become_flat_order_arrays_whatever_the_name_order():
    shuffled = list(np.random.default_rng(1).permutation(NAMES))
    records = [
        (1, _record(0.0)),
        (2, _record(0.02, 1.0, shuffled)),
        (3, _record(0.04, 2.0, NAMES)),
    ]
    rec = parse_recording(records, N_SPS)
    np.testing.assert_array_equal(rec.stamps, [0.0, 0.02, 0.04])
    for k, shift in enumerate((0.0, 1.0, 2.0)):
        np.testing.assert_allclose(rec.lengths[k], 0.4 + 0.001 * np.arange(24) + shift)
        np.testing.assert_allclose(rec.forces[k], 10.0 * np.arange(24) + shift)


def test_extra_joints_are_ignored():
    names = NAMES + ["gripper"]
    rec = {"t": 0.0, "name": names, "position": [0.5] * 25, "effort": [1.0] * 24 + [99.0]}
    parsed = parse_recording([(1, rec)], N_SPS)
    assert parsed.lengths.shape == (1, 24) and np.all(parsed.forces == 1.0)


def test_messages_with_non_finite_values_are_ignored_and_counted():
    nan_effort = _record(0.02)
    nan_effort["effort"][3] = float("nan")
    null_position = _record(0.04)
    null_position["position"][7] = None  # what a JSON encoder writes for NaN
    inf_effort = _record(0.06)
    inf_effort["effort"][0] = float("inf")
    records = [(1, _record(0.0)), (2, nan_effort), (3, null_position), (4, inf_effort)]
    records.append((5, _record(0.08, 1.0)))
    rec = parse_recording(records, N_SPS)
    assert rec.ignored == 3
    np.testing.assert_array_equal(rec.stamps, [0.0, 0.08])
    assert np.all(np.isfinite(rec.forces)) and np.all(np.isfinite(rec.lengths))


@pytest.mark.parametrize(
    "bad, message",
    [
        ([], "no records"),
        ([(4, [1, 2])], "line 4: expected an object"),
        ([(1, {**_record(0.0), "t": "soon"})], "line 1: t must be a finite number"),
        ([(1, {**_record(0.0), "t": float("nan")})], "line 1: t must be a finite number"),
        ([(1, _record(1.0)), (2, _record(1.0))], "line 2: t 1.0 s is not after the previous"),
        ([(1, {**_record(0.0), "position": [0.5] * 23})], "line 1: position must be 24 numbers"),
        ([(1, {**_record(0.0), "effort": ["a"] * 24})], "line 1: effort must be 24"),
        (
            [(1, {**_record(0.0), "effort": [float("nan")] * 24})],
            r"no records with finite values \(1 ignored\)",
        ),
        ([(1, {**_record(0.0), "name": NAMES[:-1] + [NAMES[0]]})], "named twice"),
        ([(1, {**_record(0.0), "name": NAMES[:-1]})], r"missing joints \['sp3_leg5'\]"),
        ([(1, {**_record(0.0), "name": "sp0_leg0"})], "name must be a list"),
    ],
)
def test_a_malformed_record_names_its_line(bad, message):
    with pytest.raises(RecordingError, match=message):
        parse_recording(bad, N_SPS)
