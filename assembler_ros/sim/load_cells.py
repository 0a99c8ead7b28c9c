"""24 simulated load cells: the core's statics at the forward kinematics of the legs.

The true force of each leg is ``core.statics.leg_forces`` of the stack whose SPs are the
forward kinematics (``core.fk``, warm-started from the previous solution) of the measured
leg lengths. A reading adds a fixed per-leg offset, Gaussian noise and any injected spike,
and saturates at the sensor's full scale (the wire's range). Forces in N, compression
positive, (24,) in flat leg order.
"""

from __future__ import annotations

import numpy as np

from assembler_ros.can.legs import LEGS_PER_SP, NUM_LEGS, NUM_SPS
from assembler_ros.core.chain import compose
from assembler_ros.core.checks import finite_array, is_finite_number
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.statics import leg_forces

RECOMPUTE = 0.5e-6  # m: lengths moved less than this (half the wire's 1 um) reuse the last statics


class LoadCellError(RuntimeError):
    """The measured lengths have no FK (from the warm start) or singular statics."""


class LoadCells:
    """Statics-based load cells with noise, offsets and spikes.

    Args:
        config: the Assembler (4 SPs).
        noise_std: N, standard deviation of the Gaussian noise of each reading.
        offsets: (24,) N added to every reading.
        rng: numpy Generator for the noise.
        full_scale: N, the sensor's range +-full_scale (``Protocol.force_full_scale``).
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
        self._rng = rng
        self._T = np.array([config.sp(i).T_bottom_top_rest for i in range(NUM_SPS)])
        self._lengths: np.ndarray | None = None
        self._forces = np.zeros(NUM_LEGS)

    def true_forces(self, lengths: np.ndarray) -> np.ndarray:
        """(24,) N, statics at the FK of ``lengths`` (24,) m. LoadCellError if FK fails."""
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
        try:
            forces = leg_forces(self.config, compose(T)).reshape(NUM_LEGS)
        except np.linalg.LinAlgError:
            raise LoadCellError("singular leg Jacobian at the measured lengths") from None
        self._T, self._lengths, self._forces = T, lengths.copy(), forces
        return forces.copy()

    def read(self, lengths: np.ndarray) -> np.ndarray:
        """(24,) N, what the load cells report at ``lengths``.

        True + offset + noise + spike, saturated.
        """
        noise = self._rng.normal(0.0, self.noise_std, NUM_LEGS) if self.noise_std > 0 else 0.0
        reading = self.true_forces(lengths) + self.offsets + noise + self.spikes
        # a load cell's amplifier saturates at its full scale
        return np.clip(reading, -self.full_scale, self.full_scale)
