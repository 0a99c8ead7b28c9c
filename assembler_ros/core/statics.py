"""Static leg forces of a whole chain under gravity and payload (Section 3.2, NOTES.md).

Wrench order, used everywhere in this package: ``W = [moment (3), force (3)]``, in
N m and N, in the base frame, moment taken about the base-frame origin. Leg forces
are positive in compression (the actuator pushes its plates apart), the sign a
prismatic joint's effort has in sensor_msgs/JointState.
"""

from __future__ import annotations

import numpy as np

from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.transforms import apply, cross


def gravity_wrench(mass: float | np.ndarray, point: np.ndarray, g: np.ndarray) -> np.ndarray:
    """G_m(c) = [c x (m g); m g]: the wrench of mass m at point c.

    Args:
        mass: kg, scalar or (K,) broadcast against points.
        point: (3,) or (K, 3) m, base frame.
        g: (3,) m/s^2, base frame.
    Returns:
        (6,) or (K, 6) wrench [moment; force].
    """
    f = np.multiply.outer(np.asarray(mass, dtype=float), g)
    return np.concatenate([cross(point, f), f * np.ones_like(point)], axis=-1)


def leg_joints(config: AssemblerConfig, T_base_plate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bottom and top joint positions of every leg, base frame (eq. M8).

    Returns:
        (bottom, top), each (N, 6, 3) m.
    """
    n = config.num_sps
    bottom = np.empty((n, 6, 3))
    top = np.empty((n, 6, 3))
    for i in range(n):
        sp = config.sp(i)
        bottom[i] = apply(T_base_plate[i], sp.joints_bottom)
        top[i] = apply(T_base_plate[i + 1], sp.joints_top)
    return bottom, top


def sp_wrenches(config: AssemblerConfig, T_base_plate: np.ndarray) -> np.ndarray:
    """Load carried by each SP's legs (NOTES.md statics):

        W_{N-1} = W_EE + G_{m_N}(p_N) + sum_j G_{m_LT}(shaft_{N-1,j})
        W_i = W_{i+1} + G_{m_{i+1}}(p_{i+1})
              + sum_j [G_{m_LB}(motor_{i+1,j}) + G_{m_LT}(shaft_{i,j})]

    with W_EE the payload's gravity wrench at its application point, motor CoGs at
    b + d_LB u and shaft CoGs at t - d_LT u (eq. 16).

    Args:
        T_base_plate: (N + 1, 4, 4) plate poses.
    Returns:
        (N, 6) wrenches [moment; force] on each SP's top plate from everything above.
    """
    return _sp_wrenches(config, T_base_plate, *leg_joints(config, T_base_plate))


def _sp_wrenches(
    config: AssemblerConfig, T_base_plate: np.ndarray, bottom: np.ndarray, top: np.ndarray
) -> np.ndarray:
    """sp_wrenches from the leg joints (N, 6, 3): every body's gravity wrench at once, then
    W_i as the sum over levels i..N-1 (level k: plate k + 1, SP k's shafts, SP k + 1's
    motors), a reversed cumulative sum."""
    n = config.num_sps
    u = top - bottom
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    # Six equal masses at c_j weigh as one of 6 m at their centroid:
    # sum_j c_j x m g = (sum_j c_j) x m g.
    shafts = (top - config.shaft_cog * u).mean(axis=1)
    motors = (bottom + config.motor_cog * u).mean(axis=1)
    masses = np.concatenate(
        [
            config.plate_masses[1:],
            np.full(n, 6 * config.shaft_mass),
            np.full(n - 1, 6 * config.motor_mass),
        ]
    )
    G = gravity_wrench(
        masses, np.concatenate([T_base_plate[1:, :3, 3], shafts, motors[1:]]), config.gravity
    )
    level = G[:n] + G[n : 2 * n]
    level[: n - 1] += G[2 * n :]
    payload = gravity_wrench(
        config.payload_mass, apply(T_base_plate[n], config.payload_point), config.gravity
    )
    return np.cumsum(level[::-1], axis=0)[::-1] + payload


def leg_jacobian(bottom: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Jt: column j is [b_j x u_j; u_j], the unit wrench of leg j's force (eq. M15).

    Args:
        bottom, top: (..., 6, 3) m, joint positions in the base frame.
    Returns:
        (..., 6, 6) maps leg forces (N, compression > 0) to the wrench on the top plate.
    """
    u = top - bottom
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    return np.swapaxes(np.concatenate([cross(bottom, u), u], axis=-1), -1, -2)


def leg_forces(
    config: AssemblerConfig, T_base_plate: np.ndarray, external: np.ndarray | None = None
) -> np.ndarray:
    """Leg forces tau_i solving Jt_i tau_i = -(W_i + sum_{k > i} E_k) for every SP.

    Args:
        T_base_plate: (N + 1, 4, 4) plate poses (any base pose; gravity from the config).
        external: (N, 6) wrenches E_k [moment; force] (N m, N; base frame, moment about the
            base origin) applied to plates 1..N from outside the robot (a contact, a push);
            None for none.
    Returns:
        (N, 6) N, compression positive. Singular leg geometry raises
        numpy.linalg.LinAlgError.
    """
    bottom, top = leg_joints(config, T_base_plate)
    W = _sp_wrenches(config, T_base_plate, bottom, top)
    if external is not None:
        # plate k + 1 sits on SP k and on every SP below it
        W = W + np.cumsum(np.asarray(external, dtype=float)[::-1], axis=0)[::-1]
    return np.linalg.solve(leg_jacobian(bottom, top), -W[..., None])[..., 0]


def external_wrenches(
    config: AssemblerConfig, T_base_plate: np.ndarray, residual: np.ndarray
) -> np.ndarray:
    """The external wrench on each plate that explains leg-force residuals r = measured -
    model, the inverse of ``leg_forces``' ``external`` (statics are linear in it):

        dW_i = -Jt_i r_i                     (extra load SP i's legs carry)
        E_{N} = dW_{N-1},  E_{k} = dW_{k-1} - dW_{k}   (plate k = 1 .. N - 1)

    Args:
        T_base_plate: (N + 1, 4, 4) the measured plate poses.
        residual: (N, 6) N, measured - model leg forces.
    Returns:
        (N, 6) wrenches [moment; force] on plates 1..N, base frame, moment about the base
        origin (N m, N).
    """
    bottom, top = leg_joints(config, T_base_plate)
    dW = -(leg_jacobian(bottom, top) @ np.asarray(residual, dtype=float)[..., None])[..., 0]
    return dW - np.concatenate([dW[1:], np.zeros((1, 6))])


def wrench_in_frame(T_base_frame: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """A base-frame wrench [m; f] (moment about the base origin) expressed in another frame:

        f_F = R^T f,   m_F = R^T (m - p x f)        (T_base_frame = [R p; 0 1])

    Args:
        T_base_frame: (4, 4) the frame's pose in the base frame.
        wrench: (6,) [N m, N].
    Returns:
        (6,) [moment about the frame's origin; force], frame axes.
    """
    R, p = T_base_frame[:3, :3], T_base_frame[:3, 3]
    m, f = wrench[:3], wrench[3:]
    return np.concatenate([R.T @ (m - np.cross(p, f)), R.T @ f])
