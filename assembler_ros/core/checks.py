"""Finite / shape checks on values from files, messages, parameters and callers.

Predicates only: each caller raises its own error, worded for what it checks.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def is_integer(value: Any) -> bool:
    """An int that is not a bool (True is no count)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_finite_number(value: Any) -> bool:
    """A finite int or float that is not a bool (True is no length or mass)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def finite_array(value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray | None:
    """``value`` as a float array when it converts, has ``shape`` (any if None) and holds
    only finite numbers; None otherwise."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if shape is not None and a.shape != shape:
        return None
    return a if np.all(np.isfinite(a)) else None


def first_nonfinite(values: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first NaN or infinite element of ``values`` (row-major), or None."""
    bad = np.argwhere(~np.isfinite(values))
    return tuple(int(i) for i in bad[0]) if bad.size else None
