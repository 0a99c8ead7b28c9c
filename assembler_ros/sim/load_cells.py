"""24 simulated load cells: the core's statics at the forward kinematics of the legs.

The true force of each leg is ``core.statics.leg_forces`` of the stack whose SPs are the
forward kinematics (``core.fk``, warm-started from the previous solution) of the measured
leg lengths, with the payload of the config the cells are given (the one the simulated
robot really carries) and any external force applied to a plate (a contact, a push). A
reading adds a fixed per-leg offset, Gaussian noise, any injected spike and drift,
saturates at the sensor's full scale (the wire's range) and is rounded to the wire's 1 mN.
Sensor faults: a frozen cell repeats its last reading, a dead one reads 0. Forces in N,
compression positive, (24,) in flat leg order.
"""

from __future__ import annotations

import numpy as np

from assembler_ros.can.legs import LEGS_PER_SP, NUM_LEGS, NUM_SPS
from assembler_ros.can.protocol import mN_to_newtons, newtons_to_mN
from assembler_ros.core.chain import compose
from assembler_ros.core.checks import finite_array, is_finite_number
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.transforms import cross

RECOMPUTE = 0.5e-6  # m: lengths moved less than this (half the wire's 1 um) reuse the last statics


class LoadCellError(RuntimeError):
    """The measured lengths have no FK (from the warm start) or singular statics."""


def point_force_wrenches(
    T_base_plate: np.ndarray, forces: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """E_k = [c_k x f_k; f_k], c_k = T_base_plate[k] p_k: the wrench of a force f_k applied
    at the point p_k of plate k's frame.

    Args:
        T_base_plate: (K, 4, 4) the plates' poses.
        forces: (K, 3) N, base frame.
        points: (K, 3) m, each in its plate's frame.
    Returns:
        (K, 6) wrenches [moment about the base origin (N m); force (N)], base frame.
    """
    c = np.einsum("kij,kj->ki", T_base_plate[:, :3, :3], points) + T_base_plate[:, :3, 3]
    return np.concatenate([cross(c, forces), forces], axis=-1)


def _is_index(value) -> bool:
    """An int or numpy integer, not a bool (True is no index)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _vector3(value, what: str) -> np.ndarray:
    """``value`` as (3,) finite floats; ValueError naming ``what`` otherwise."""
    a = finite_array(value, (3,))
    if a is None:
        raise ValueError(f"{what}: expected 3 finite numbers, got {value!r}")
    return a


class LoadCells:
    """Statics-based load cells with noise, offsets, spikes, drift and sensor faults.

    Args:
        config: the Assembler (4 SPs) with the payload the simulated robot carries.
        noise_std: N, standard deviation of the Gaussian noise of each reading.
        offsets: (24,) N added to every reading.
        rng: numpy Generator for the noise.
        full_scale: N, the sensor's range +-full_scale (``Protocol.force_full_scale``).

    ``spikes`` (24,) N is added to the readings while set (fault injection); the other
    injections are methods. Legs are flat indices (numpy index arrays or lists).
    """

    def __init__(
        self,
        config: AssemblerConfig,
        noise_std: float,
        offsets: np.ndarray,
        rng: np.random.Generator,
        full_scale: float,
    ):
        if config.num_sps != NUM_SPS:
            raise ValueError(f"the leg bus carries {NUM_SPS} SPs, the config has {config.num_sps}")
        offsets = np.array(offsets, dtype=float)
        if finite_array(offsets, (NUM_LEGS,)) is None:
            raise ValueError(
                f"load-cell offsets: expected {NUM_LEGS} finite numbers, got {offsets.tolist()}"
            )
        if not (is_finite_number(noise_std) and noise_std >= 0):
            raise ValueError(f"load-cell noise_std must be finite and >= 0, got {noise_std}")
        self.config = config
        self.noise_std = float(noise_std)
        self.full_scale = float(full_scale)
        self.offsets = offsets
        self.spikes = np.zeros(NUM_LEGS)  # N, added while set (fault injection)
        self._frozen = np.zeros(NUM_LEGS, dtype=bool)
        self._dead = np.zeros(NUM_LEGS, dtype=bool)
        self._drift_rate = np.zeros(NUM_LEGS)  # N/s
        self._drift_since = np.zeros(NUM_LEGS)  # s of the caller's clock when each was set
        self._last = np.full(NUM_LEGS, np.nan)  # N, the last reading (NaN: none yet)
        self._external_force = np.zeros((NUM_SPS, 3))  # N, base frame, on plates 1..N
        self._external_point = np.zeros((NUM_SPS, 3))  # m, each in its plate's frame
        self._rng = rng
        self._T = np.array([config.sp(i).T_bottom_top_rest for i in range(NUM_SPS)])
        self._lengths: np.ndarray | None = None
        self._forces = np.zeros(NUM_LEGS)

    # -- fault injection --

    def freeze(self, legs, frozen: bool = True) -> None:
        """A stuck sensor: each of ``legs`` repeats its last reading exactly (no noise, no
        change; one never read yet freezes at its next reading). ``frozen=False`` frees it."""
        self._frozen[legs] = frozen

    def kill(self, legs, dead: bool = True) -> None:
        """A dead sensor (a broken wire): each of ``legs`` reads 0 N until ``dead=False``."""
        self._dead[legs] = dead

    def drift(self, legs, rate: float, t: float) -> None:
        """From ``t`` (s, the clock :meth:`read` is given) each of ``legs`` reads
        ``rate`` (N/s) x (time since ``t``) more; a new rate starts again from 0, rate 0
        removes the drift."""
        if not is_finite_number(rate):
            raise ValueError(f"drift rate: expected a finite number of N/s, got {rate!r}")
        self._drift_rate[legs] = rate
        self._drift_since[legs] = t

    def apply_external_force(self, plate: int, force, point=(0.0, 0.0, 0.0)) -> None:
        """Apply ``force`` (3,) N, base frame, at ``point`` (3,) m of plate ``plate``'s
        frame (1..N, N the end effector), replacing any force on that plate; a zero force
        removes it. Recomputed at every pose the plate takes."""
        if not (_is_index(plate) and 1 <= plate <= NUM_SPS):
            raise ValueError(f"external force: plate must be 1..{NUM_SPS}, got {plate!r}")
        f = _vector3(force, "external force")
        p = _vector3(point, "external force point")
        self._external_force[plate - 1] = f
        self._external_point[plate - 1] = p
        self._lengths = None  # the cached statics had the old force

    def applied_wrenches(self, T_base_plate: np.ndarray) -> np.ndarray | None:
        """(N, 6) the applied forces' wrenches on plates 1..N at the plate poses
        ``T_base_plate`` (N + 1, 4, 4) (``point_force_wrenches``), None when none is applied."""
        if not np.any(self._external_force):
            return None
        return point_force_wrenches(T_base_plate[1:], self._external_force, self._external_point)

    # -- readings --

    def true_forces(self, lengths: np.ndarray) -> np.ndarray:
        """(24,) N, statics (with the external forces) at the FK of ``lengths`` (24,) m.

        LoadCellError if FK fails."""
        lengths = np.asarray(lengths, dtype=float)
        if self._lengths is not None and np.max(np.abs(lengths - self._lengths)) < RECOMPUTE:
            return self._forces.copy()
        per_sp = lengths.reshape(NUM_SPS, LEGS_PER_SP)
        results = chain_forward_kinematics(self.config.sps, per_sp, self._T)
        for i, result in enumerate(results):
            if not result.ok:
                raise LoadCellError(
                    f"SP {i}: no forward kinematics for lengths {np.round(per_sp[i], 6).tolist()} "
                    f"(residual {result.residual:.2e} m)"
                )
        T = np.array([result.T_bottom_top for result in results])
        plates = compose(T)
        try:
            forces = leg_forces(self.config, plates, self.applied_wrenches(plates))
        except np.linalg.LinAlgError:
            raise LoadCellError("singular leg Jacobian at the measured lengths") from None
        self._T, self._lengths, self._forces = T, lengths.copy(), forces.reshape(NUM_LEGS)
        return self._forces.copy()

    def read(self, lengths: np.ndarray, t: float = 0.0) -> np.ndarray:
        """(24,) N, what the load cells report at ``lengths`` (24,) m at time ``t`` (s, the
        drift's clock).

        True + offset + noise + spike + drift, saturated, rounded to the wire's 1 mN; a
        frozen cell its last reading, a dead one 0.
        """
        noise = self._rng.normal(0.0, self.noise_std, NUM_LEGS) if self.noise_std > 0 else 0.0
        drift = self._drift_rate * (t - self._drift_since)
        live = self.true_forces(lengths) + self.offsets + noise + self.spikes + drift
        # a load cell's amplifier saturates at its full scale
        live = mN_to_newtons(newtons_to_mN(np.clip(live, -self.full_scale, self.full_scale)))
        held = self._frozen & np.isfinite(self._last)
        reading = np.where(self._dead, 0.0, np.where(held, self._last, live))
        self._last = reading
        return reading.copy()
