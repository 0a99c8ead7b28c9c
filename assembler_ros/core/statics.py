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
    g = config.gravity
    bottom, top = leg_joints(config, T_base_plate)
    u = top - bottom
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    motors = bottom + config.motor_cog * u
    shafts = top - config.shaft_cog * u
    n = config.num_sps
    W = np.empty((n, 6))
    payload_at = apply(T_base_plate[n], config.payload_point)
    acc = gravity_wrench(config.payload_mass, payload_at, g)
    # Six equal masses at c_j weigh as one of 6 m at their centroid:
    # sum_j c_j x m g = (sum_j c_j) x m g.
    shaft_sets = 6 * config.shaft_mass, shafts.mean(axis=1)
    motor_sets = 6 * config.motor_mass, motors.mean(axis=1)
    for i in range(n - 1, -1, -1):
        acc = acc + gravity_wrench(config.plate_masses[i + 1], T_base_plate[i + 1][:3, 3], g)
        acc = acc + gravity_wrench(shaft_sets[0], shaft_sets[1][i], g)
        if i + 1 < n:
            acc = acc + gravity_wrench(motor_sets[0], motor_sets[1][i + 1], g)
        W[i] = acc
    return W


def leg_jacobian(bottom: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Jt: column j is [b_j x u_j; u_j], the unit wrench of leg j's force (eq. M15).

    Args:
        bottom, top: (6, 3) m, joint positions in the base frame.
    Returns:
        (6, 6) maps leg forces (N, compression > 0) to the wrench on the top plate.
    """
    u = top - bottom
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    return np.concatenate([cross(bottom, u), u], axis=1).T


def leg_forces(config: AssemblerConfig, T_base_plate: np.ndarray) -> np.ndarray:
    """Leg forces tau_i solving Jt_i tau_i = -W_i for every SP.

    Args:
        T_base_plate: (N + 1, 4, 4) plate poses (any base pose; gravity from the config).
    Returns:
        (N, 6) N, compression positive. Singular leg geometry raises
        numpy.linalg.LinAlgError.
    """
    W = sp_wrenches(config, T_base_plate)
    bottom, top = leg_joints(config, T_base_plate)
    Jt = np.array([leg_jacobian(b, t) for b, t in zip(bottom, top)])
    return np.linalg.solve(Jt, -W[..., None])[..., 0]
