"""Contact detection: an external force on the end effector that was not there at rest.

The leg-force residuals mapped back through the statics (``core.statics.external_wrenches``)
give the external wrench on each plate; the end effector's force F (base frame) is compared
with a reference F_ref, the mean of F over the last ``still_time`` while the robot held
still. A payload other than the model's weighs the same m g at every pose, so it sits in
F_ref and never trips the detector; a force that starts during a motion does:

    contact  <=>  |F - F_ref| > force_threshold  on every sample for at least hold_time

(the time from the last sample under the threshold, so the first sample over it counts for
its own period). Until the robot has held still for ``still_time`` there is no reference
and no detection. A reference keeps following the force while the robot stays still, so a
load put on a still robot is taken in within ``still_time``. Forces in N, base frame;
times in s (any one clock).
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class ContactSettings:
    """enabled: detect at all. force_threshold: N on |F - F_ref|. hold_time: s over it.
    still_time: s of holding still the reference averages."""

    enabled: bool
    force_threshold: float
    hold_time: float
    still_time: float


@dataclasses.dataclass(frozen=True, eq=False)
class ContactReport:
    """status: ``contact``, ``clear``, ``no reference`` (not yet still for still_time) or
    ``disabled``. force: (3,) N, F - F_ref in the base frame (NaN without a reference).
    magnitude: N, its norm. duration: s over the threshold (0 when under). message: one
    line (``contact: external force 31.2 N on the end effector (threshold 20.0 N)``)."""

    status: str
    force: np.ndarray
    magnitude: float
    duration: float
    message: str


class ContactDetector:
    """The detector's state over a stream of end-effector forces (module docstring)."""

    def __init__(self) -> None:
        self._still: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        self._still_since: float | None = None  # s, first sample of the current still run
        self.reference: np.ndarray | None = None  # (3,) N, F_ref
        self._last_under: float | None = None  # s, last sample under the threshold

    def update(
        self, t: float, force: np.ndarray, still: bool, settings: ContactSettings
    ) -> ContactReport:
        """Take one sample: ``force`` (3,) N, the end effector's external force in the base
        frame at time ``t`` s (increasing); ``still`` whether the robot held still. Compared
        with the reference before the sample joins it."""
        force = np.asarray(force, dtype=float)
        threshold = settings.force_threshold
        if self.reference is None:
            diff, magnitude, duration = np.full(3, np.nan), float("nan"), 0.0
        else:
            diff = force - self.reference
            magnitude = float(np.linalg.norm(diff))
            if not magnitude > threshold or self._last_under is None:
                self._last_under = t
            duration = t - self._last_under
        self._follow(t, force, still, settings.still_time)
        if not settings.enabled:
            return ContactReport("disabled", diff, magnitude, duration, "contact detection off")
        if np.isnan(magnitude):
            return ContactReport(
                "no reference",
                diff,
                magnitude,
                duration,
                f"no reference yet: the robot has not held still for {settings.still_time:g} s",
            )
        if duration >= settings.hold_time and magnitude > threshold:
            return ContactReport(
                "contact",
                diff,
                magnitude,
                duration,
                f"contact: external force {magnitude:.1f} N on the end effector "
                f"(threshold {threshold:.1f} N)",
            )
        return ContactReport(
            "clear",
            diff,
            magnitude,
            duration,
            f"no contact: end-effector force {magnitude:.1f} N from its reference at rest "
            f"(threshold {threshold:.1f} N)",
        )

    def _follow(self, t: float, force: np.ndarray, still: bool, still_time: float) -> None:
        """F_ref = mean of F over the last ``still_time`` of the current still run, once the
        run is that long; kept as it is while the robot moves."""
        if not still:
            self._still.clear()
            self._still_since = None
            return
        if self._still_since is None:
            self._still_since = t
        self._still.append((t, force))
        while self._still and self._still[0][0] < t - still_time:
            self._still.popleft()
        if t - self._still_since >= still_time:
            self.reference = np.mean([f for _, f in self._still], axis=0)
