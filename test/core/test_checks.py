"""The finite / shape predicates (assembler_ros.core.checks)."""

import math

import numpy as np
import pytest

from assembler_ros.core.checks import finite_array, first_nonfinite, is_finite_number, is_integer


@pytest.mark.parametrize(
    "value, integer, number",
    [
        (3, True, True),
        (-1, True, True),
        (2.5, False, True),
        (np.float64(0.1), False, True),
        (True, False, False),  # a bool is neither: True is no count, length or mass
        (math.nan, False, False),
        (math.inf, False, False),
        ("1", False, False),
        (None, False, False),
        ([1.0], False, False),
    ],
)
def test_scalars(value, integer, number):
    assert is_integer(value) is integer
    assert is_finite_number(value) is number


def test_finite_array_converts_and_checks_shape_and_values():
    a = finite_array([1, 2.5, 3])
    assert a.dtype == float and a.tolist() == [1.0, 2.5, 3.0]
    assert finite_array([[0.0] * 3] * 6, (6, 3)).shape == (6, 3)
    assert finite_array([0.0, 0.1], (3,)) is None
    assert finite_array([0.0, math.inf, 0.0], (3,)) is None
    assert finite_array([0.0, math.nan]) is None
    assert finite_array(["up", 0.0, 0.0]) is None  # does not convert
    assert finite_array([[1.0], [1.0, 2.0]]) is None  # ragged
    assert finite_array(None) is None
    assert finite_array([]).shape == (0,)


def test_first_nonfinite_is_row_major():
    assert first_nonfinite(np.array([1.0, 2.0])) is None
    assert first_nonfinite(np.array([1.0, math.inf, math.nan])) == (1,)
    grid = np.zeros((3, 4))
    grid[2, 0] = grid[1, 3] = math.nan
    assert first_nonfinite(grid) == (1, 3)
    assert all(type(i) is int for i in first_nonfinite(grid))
