"""Load-cell calibration: each leg's offset and noise from readings at a held pose.

With the robot still at a known pose and payload, reading k of a leg's load cell is the
model's force there plus the cell's offset plus noise:

    reading_k = model_k + offset + noise_k        (k = 1..K)

so the offset is the mean of reading - model over the K readings and the noise the sample
standard deviation of the same differences (:func:`estimate_offsets`). The offsets hold
only for the payload they were taken with: a payload other than the model's becomes part
of them. :class:`OffsetCollector` gathers the K readings while the robot holds still.

The calibration file (YAML, msg_docs/state.md) holds one value per joint name:

    load_cell_offsets_N: {sp0_leg0: 1.234, ...}    # N, subtracted from each reading
    noise_std_N: {sp0_leg0: 0.201, ...}            # N, std of one reading at rest
    samples: 100                                   # readings averaged
    payload_mass_kg: 5.0                           # the model's payload while calibrating
    stamp: 1712345678.25                           # epoch s of the last reading

Forces in N (compression positive), (M,) arrays in flat leg order (``core.joints``).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from assembler_ros.core.checks import first_nonfinite, is_finite_number, is_integer

WIRE_RESOLUTION = 1e-3  # N, one step of a load-cell reading on the CAN wire
MIN_SAMPLES = 2  # readings a standard deviation needs
FILE_KEYS = ("load_cell_offsets_N", "noise_std_N", "samples", "payload_mass_kg", "stamp")


class CalibrationError(ValueError):
    """A calibration file or its readings are unusable; the text names the problem."""


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Per-leg load-cell offsets and noise.

    status: ``ok`` (estimated or loaded), ``none`` (never calibrated: zero offsets, noise
    unknown) or ``aborted`` (collection stopped: ``message`` says why; offsets zero).
    offsets: (M,) N, subtracted from each reading. noise_std: (M,) N, standard deviation of
    one reading at rest (NaN when unknown). samples: readings averaged. payload_mass: kg,
    the model's payload while calibrating (NaN when unknown). stamp: epoch s of the last
    reading (NaN when unknown).
    """

    status: str
    offsets: np.ndarray
    noise_std: np.ndarray
    samples: int
    message: str
    payload_mass: float = math.nan
    stamp: float = math.nan


def no_calibration(num_legs: int, message: str = "not calibrated: offsets 0") -> Calibration:
    """Zero offsets, unknown noise (status ``none``)."""
    return Calibration("none", np.zeros(num_legs), np.full(num_legs, np.nan), 0, message)


def estimate_offsets(
    readings: np.ndarray, model: np.ndarray, payload_mass: float, stamp: float
) -> Calibration:
    """offset = mean_k(reading_k - model_k), noise_std = std_k(reading_k - model_k) (ddof 1).

    Args:
        readings: (K, M) N, raw load-cell readings at a held pose, K >= 2.
        model: (K, M) N, the model's leg forces for each reading (or (M,) for all).
        payload_mass: kg, the model's payload.
        stamp: epoch s of the last reading.
    Returns:
        status ``ok``. CalibrationError for fewer than 2 readings or a non-finite value.
    """
    readings = np.asarray(readings, dtype=float)
    diff = readings - np.asarray(model, dtype=float)
    if readings.ndim != 2 or readings.shape[0] < MIN_SAMPLES:
        raise CalibrationError(
            f"calibration needs (K, M) readings with K >= {MIN_SAMPLES}, got {readings.shape}"
        )
    if (bad := first_nonfinite(diff)) is not None:
        raise CalibrationError(f"reading {bad[0]} of leg {bad[1]} (or its model) is not finite")
    offsets, noise = diff.mean(axis=0), diff.std(axis=0, ddof=1)
    k = readings.shape[0]
    return Calibration(
        "ok",
        offsets,
        noise,
        k,
        f"offsets from {k} readings: |offset| up to {np.max(np.abs(offsets)):.2f} N, "
        f"noise {np.min(noise):.3f}..{np.max(noise):.3f} N, payload {payload_mass:.2f} kg",
        float(payload_mass),
        float(stamp),
    )


class OffsetCollector:
    """Gathers ``samples`` readings while the robot holds still, then the offsets.

    Each :meth:`add` takes one reading; the robot moving (a leg more than ``still_tol`` m
    from its length at the first reading) or a non-finite reading aborts the collection.

    Args:
        samples: readings to average, >= 2.
        still_tol: m, how far a leg may move during the collection.
        payload_mass: kg, the model's payload (recorded with the offsets).
        names: the M joint names, for the messages.
    """

    def __init__(
        self, samples: int, still_tol: float, payload_mass: float, names: Sequence[str]
    ) -> None:
        if not is_integer(samples) or samples < MIN_SAMPLES:
            raise CalibrationError(f"samples must be an integer >= {MIN_SAMPLES}, got {samples}")
        self.samples = samples
        self.still_tol = float(still_tol)
        self.payload_mass = float(payload_mass)
        self.names = list(names)
        self._start: np.ndarray | None = None
        self._readings: list[np.ndarray] = []
        self._model: list[np.ndarray] = []

    @property
    def collected(self) -> int:
        """Readings taken so far."""
        return len(self._readings)

    def add(
        self, t: float, lengths: np.ndarray, readings: np.ndarray, model: np.ndarray
    ) -> Calibration | None:
        """Take one reading: None while collecting, then the result (``ok`` or ``aborted``).

        Args:
            t: epoch s of the reading.
            lengths: (M,) m, measured leg lengths.
            readings: (M,) N, raw load-cell readings.
            model: (M,) N, the model's forces at the measured pose.
        """
        lengths = np.asarray(lengths, dtype=float)
        if self._start is None:
            self._start = lengths.copy()
        moved = np.abs(lengths - self._start)
        worst = int(np.argmax(moved))
        if moved[worst] > self.still_tol:
            return self._aborted(
                f"the robot moved: {self.names[worst]} changed by {1e6 * moved[worst]:.1f} um "
                f"(still_tol {1e6 * self.still_tol:.1f} um)"
            )
        readings = np.asarray(readings, dtype=float)
        bad = [n for n, v in zip(self.names, readings) if not np.isfinite(v)]
        if bad:
            return self._aborted(f"load cells {bad} read no finite force")
        self._readings.append(readings.copy())
        self._model.append(np.asarray(model, dtype=float).copy())
        if self.collected < self.samples:
            return None
        return estimate_offsets(
            np.array(self._readings), np.array(self._model), self.payload_mass, t
        )

    def _aborted(self, why: str) -> Calibration:
        m = len(self.names)
        return Calibration(
            "aborted",
            np.zeros(m),
            np.full(m, np.nan),
            self.collected,
            f"calibration aborted after {self.collected} of {self.samples} readings: {why}",
            self.payload_mass,
        )


def calibration_document(calibration: Calibration, names: Sequence[str]) -> dict[str, Any]:
    """The file's contents (module docstring) of an ``ok`` calibration."""
    return {
        "load_cell_offsets_N": {n: float(v) for n, v in zip(names, calibration.offsets)},
        "noise_std_N": {n: float(v) for n, v in zip(names, calibration.noise_std)},
        "samples": int(calibration.samples),
        "payload_mass_kg": float(calibration.payload_mass),
        "stamp": float(calibration.stamp),
    }


def save_calibration(path: str | os.PathLike, calibration: Calibration, names: Sequence[str]):
    """Write the calibration file (replacing it whole: a reader never sees half a file);
    OSError from the file system."""
    path = Path(path)
    text = yaml.safe_dump(calibration_document(calibration, names), sort_keys=False)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def load_calibration(path: str | os.PathLike, names: Sequence[str]) -> Calibration:
    """The calibration in a file (status ``ok``). FileNotFoundError when it does not exist;
    CalibrationError naming the file and the problem when it is malformed: not YAML, a key
    missing or unknown, a leg missing or unknown, a value not a finite number (a noise or a
    payload below 0, samples not an integer >= 2)."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as e:
        raise CalibrationError(f"{path}: not YAML ({e})".replace("\n", " ")) from None
    try:
        return calibration_from_document(doc, names)
    except CalibrationError as e:
        raise CalibrationError(f"{path}: {e}") from None


def calibration_from_document(doc: Any, names: Sequence[str]) -> Calibration:
    """The calibration a file's parsed contents hold; CalibrationError naming the problem."""
    if not isinstance(doc, dict):
        raise CalibrationError(f"expected a mapping with keys {list(FILE_KEYS)}")
    if problem := _unknown_missing(list(doc), FILE_KEYS, "key"):
        raise CalibrationError(problem)
    offsets = _per_leg(doc, "load_cell_offsets_N", names, low=-math.inf)
    noise = _per_leg(doc, "noise_std_N", names, low=0.0)
    samples, mass, stamp = doc["samples"], doc["payload_mass_kg"], doc["stamp"]
    if not is_integer(samples) or samples < MIN_SAMPLES:
        raise CalibrationError(f"samples: expected an integer >= {MIN_SAMPLES}, got {samples!r}")
    if not is_finite_number(mass) or mass < 0:
        raise CalibrationError(f"payload_mass_kg: expected a finite number >= 0, got {mass!r}")
    if not is_finite_number(stamp):
        raise CalibrationError(f"stamp: expected a finite number (epoch s), got {stamp!r}")
    return Calibration(
        "ok",
        offsets,
        noise,
        samples,
        f"offsets from {samples} readings at payload {mass:.2f} kg",
        float(mass),
        float(stamp),
    )


def _per_leg(doc: dict, key: str, names: Sequence[str], low: float) -> np.ndarray:
    """(M,) values of ``doc[key]``, a mapping joint name -> finite number >= ``low``."""
    table = doc[key]
    if not isinstance(table, dict):
        raise CalibrationError(f"{key}: expected a mapping joint name -> N")
    if problem := _unknown_missing(list(table), names, "leg"):
        raise CalibrationError(f"{key}: {problem}")
    for n in names:
        v = table[n]
        if not is_finite_number(v) or v < low:
            rule = "a finite number" if low == -math.inf else f"a finite number >= {low:g}"
            raise CalibrationError(f"{key}: {n} must be {rule} (N), got {v!r}")
    return np.array([float(table[n]) for n in names])


def _unknown_missing(found: Sequence[Any], expected: Sequence[str], what: str) -> str | None:
    """'unknown key(s) [...]; missing key(s) [...]' for what differs, or None."""
    unknown = [k for k in found if k not in expected]
    missing = [k for k in expected if k not in found]
    parts = [
        f"{word} {what}s {ks}" for word, ks in (("unknown", unknown), ("missing", missing)) if ks
    ]
    return "; ".join(parts) or None
