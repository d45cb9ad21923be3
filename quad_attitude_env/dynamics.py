"""Quadrotor attitude dynamics: pure, batched array functions (the one implementation of the physics).

Every array has a leading batch axis ``N``; the single-env class is the batch of one. Nothing here keeps
state or draws random numbers: disturbances and parameter draws come in as arguments.

State ``x`` (N, 11): unit quaternion body→world ``(qw, qx, qy, qz)``, body rates ``(p, q, r)`` [rad/s],
rotor speeds ``n1..n4`` [rpm].

Equations (FRD body frame, see :mod:`quad_attitude_env.params`):

- ``q̇ = ½ · q ⊗ (0, ω)``
- ``J·ω̇ = −ω × (J·ω) + τ + τ_d`` with ``τ = Σ_i (−y_i·f_i, x_i·f_i, s_i·d_i)``,
  ``f_i = c_T,i·n_i²`` [N] and ``d_i = c_M,i·n_i²`` [N·m]
- ``ṅ_i = (n_cmd,i − n_i) / τ_m``

Integrated with classic fixed-step RK4; commands and disturbance torque are held over a control step
(zero-order hold) and the quaternion is renormalized after each substep.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

STATE_DIM = 11
QUAT = slice(0, 4)
RATES = slice(4, 7)
ROTORS = slice(7, 11)


class Plant(NamedTuple):
    """True (possibly randomized) plant parameters, one row per env."""

    inertia: np.ndarray
    """(N, 3) principal inertia [kg·m²]."""
    motor_tau: np.ndarray
    """(N,) rotor time constant [s]."""
    thrust_coef: np.ndarray
    """(N, 4) per-rotor c_T times effectiveness [N/rpm²]."""
    drag_coef: np.ndarray
    """(N, 4) per-rotor c_M times effectiveness [N·m/rpm²]."""
    rotor_x: np.ndarray
    """(4,) rotor x positions [m]."""
    rotor_y: np.ndarray
    """(4,) rotor y positions [m]."""
    rotor_spin: np.ndarray
    """(4,) sign of each rotor's reaction torque about +z_body."""


def rotor_wrench(n: np.ndarray, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Total thrust [N] (N,) and body torque [N·m] (N, 3) produced by rotor speeds ``n`` [rpm] (N, 4)."""
    n2 = n * n
    f = plant.thrust_coef * n2
    d = plant.drag_coef * n2
    torque = np.stack(
        (-(f * plant.rotor_y).sum(axis=1), (f * plant.rotor_x).sum(axis=1), (d * plant.rotor_spin).sum(axis=1)),
        axis=1,
    )
    return f.sum(axis=1), torque


def derivative(x: np.ndarray, n_cmd: np.ndarray, tau_d: np.ndarray, plant: Plant) -> np.ndarray:
    """Time derivative of the state ``x`` (N, 11) for rotor commands ``n_cmd`` [rpm] (N, 4) and
    disturbance torque ``tau_d`` [N·m] (N, 3)."""
    qw, qx, qy, qz = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
    p, q, r = x[:, 4], x[:, 5], x[:, 6]
    n = x[:, ROTORS]
    _, torque = rotor_wrench(n, plant)
    torque = torque + tau_d
    jx, jy, jz = plant.inertia[:, 0], plant.inertia[:, 1], plant.inertia[:, 2]
    dx = np.empty_like(x)
    dx[:, 0] = 0.5 * (-qx * p - qy * q - qz * r)
    dx[:, 1] = 0.5 * (qw * p + qy * r - qz * q)
    dx[:, 2] = 0.5 * (qw * q - qx * r + qz * p)
    dx[:, 3] = 0.5 * (qw * r + qx * q - qy * p)
    dx[:, 4] = ((jy - jz) * q * r + torque[:, 0]) / jx
    dx[:, 5] = ((jz - jx) * p * r + torque[:, 1]) / jy
    dx[:, 6] = ((jx - jy) * p * q + torque[:, 2]) / jz
    dx[:, ROTORS] = (n_cmd - n) / plant.motor_tau[:, None]
    return dx


def rk4_step(
    x: np.ndarray, n_cmd: np.ndarray, tau_d: np.ndarray, plant: Plant, dt: float, substeps: int
) -> np.ndarray:
    """Advance ``x`` by ``substeps`` RK4 steps of ``dt`` [s] each, inputs held constant. Returns a new array."""
    for _ in range(substeps):
        k1 = derivative(x, n_cmd, tau_d, plant)
        k2 = derivative(x + 0.5 * dt * k1, n_cmd, tau_d, plant)
        k3 = derivative(x + 0.5 * dt * k2, n_cmd, tau_d, plant)
        k4 = derivative(x + dt * k3, n_cmd, tau_d, plant)
        x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x[:, QUAT] /= np.linalg.norm(x[:, QUAT], axis=1, keepdims=True)
    return x


def mix(
    torque_cmd: np.ndarray, thrust: float, allocation_inverse: np.ndarray, rpm_min: float, rpm_max: float
) -> np.ndarray:
    """Rotor speed commands [rpm] (N, 4) for body torques ``torque_cmd`` [N·m] (N, 3) at collective
    ``thrust`` [N], through the nominal allocation inverse.

    Saturation: each rotor's n² is clipped to [rpm_min², rpm_max²] independently, so a demand beyond the
    rotors' reach is delivered distorted (as on a real airframe without a desaturating mixer).
    """
    wrench = np.concatenate((np.full((torque_cmd.shape[0], 1), thrust), torque_cmd), axis=1)
    n2 = wrench @ allocation_inverse.T
    return np.sqrt(np.clip(n2, rpm_min**2, rpm_max**2))


# ---- attitude representations --------------------------------------------------------------------------
def quat_to_euler(quat: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (φ, θ, ψ) [rad] (N, 3) of unit quaternions (N, 4); θ ∈ [−π/2, π/2], φ, ψ ∈ (−π, π]."""
    qw, qx, qy, qz = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    roll = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return np.stack((roll, pitch, yaw), axis=1)


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4) of ZYX Euler angles (φ, θ, ψ) [rad] (N, 3)."""
    half = 0.5 * np.asarray(euler, dtype=float)
    cr, sr = np.cos(half[:, 0]), np.sin(half[:, 0])
    cp, sp = np.cos(half[:, 1]), np.sin(half[:, 1])
    cy, sy = np.cos(half[:, 2]), np.sin(half[:, 2])
    return np.stack(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ),
        axis=1,
    )


def euler_rates_to_body_rates(euler: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r) [rad/s] that produce ZYX Euler-angle rates at attitude ``euler`` (both (N, 3))."""
    roll, pitch = euler[:, 0], euler[:, 1]
    droll, dpitch, dyaw = euler_rates[:, 0], euler_rates[:, 1], euler_rates[:, 2]
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    return np.stack(
        (droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw),
        axis=1,
    )


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles [rad] to (−π, π]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def plant_from_params(params, n: int = 1) -> Plant:
    """The nominal plant of :class:`~quad_attitude_env.params.QuadParams` repeated for ``n`` envs."""
    x, y, spin = params.rotor_geometry
    return Plant(
        inertia=np.tile(np.asarray(params.inertia, dtype=float), (n, 1)),
        motor_tau=np.full(n, params.motor_tau),
        thrust_coef=np.full((n, 4), params.thrust_coef),
        drag_coef=np.full((n, 4), params.drag_coef),
        rotor_x=x,
        rotor_y=y,
        rotor_spin=spin,
    )
