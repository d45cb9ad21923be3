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

How the code is laid out (speed without a second copy of the physics)
---------------------------------------------------------------------
The physics is written once, as :func:`~quad_attitude_env.jit.jitable` helpers on *one env's scalars*
(``_deriv``, ``_rk4_substep``, ``_mix_rotor``, ``_quat_to_euler``, ...). The task kernel
(:mod:`quad_attitude_env.kernel`) calls them per env row, compiled by numba or as vectorized numpy; the public
functions below (:func:`derivative`, :func:`rk4_step`, :func:`mix`, ...) are the numpy form of the same helpers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import clamp, jitable, wrap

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


# ======================================================================================================
# Scalar-or-column helpers: the one implementation. Each works on scalars (numba) and on equal-length
# arrays (numpy). Only elementwise operations, no Python branches on values (use ``select``).
# ======================================================================================================
@jitable
def _wrench(n1, n2, n3, n4, ct, cm, geo):
    """Total thrust [N] and body torque (τx, τy, τz) [N·m] of rotor speeds [rpm]; ``ct``, ``cm`` 4-tuples of
    coefficients, ``geo`` the 12-tuple (x1..x4, y1..y4, s1..s4) of rotor positions [m] and spin signs."""
    ct1, ct2, ct3, ct4 = ct
    cm1, cm2, cm3, cm4 = cm
    x1, x2, x3, x4, y1, y2, y3, y4, s1, s2, s3, s4 = geo
    f1, f2, f3, f4 = ct1 * (n1 * n1), ct2 * (n2 * n2), ct3 * (n3 * n3), ct4 * (n4 * n4)
    d1, d2, d3, d4 = cm1 * (n1 * n1), cm2 * (n2 * n2), cm3 * (n3 * n3), cm4 * (n4 * n4)
    thrust = f1 + f2 + f3 + f4
    tx = -(f1 * y1 + f2 * y2 + f3 * y3 + f4 * y4)
    ty = f1 * x1 + f2 * x2 + f3 * x3 + f4 * x4
    tz = d1 * s1 + d2 * s2 + d3 * s3 + d4 * s4
    return thrust, tx, ty, tz


@jitable
def _deriv(s, u, pl, geo):
    """State derivative. ``s`` the 11-tuple state, ``u`` the 7-tuple (n_cmd 1..4 [rpm], τ_d x, y, z [N·m]),
    ``pl`` the 15-tuple plant (Jx, Jy, Jz, 1/Jx, 1/Jy, 1/Jz, 1/τ_m, c_T 1..4, c_M 1..4) (reciprocals, not
    divisions, in the hot loop: ~7 % faster)."""
    qw, qx, qy, qz, p, q, r, n1, n2, n3, n4 = s
    c1, c2, c3, c4, tdx, tdy, tdz = u
    jx, jy, jz, ijx, ijy, ijz, itau, ct1, ct2, ct3, ct4, cm1, cm2, cm3, cm4 = pl
    _, tx, ty, tz = _wrench(n1, n2, n3, n4, (ct1, ct2, ct3, ct4), (cm1, cm2, cm3, cm4), geo)
    return (
        0.5 * (-qx * p - qy * q - qz * r),
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q - qx * r + qz * p),
        0.5 * (qw * r + qx * q - qy * p),
        ((jy - jz) * q * r + (tx + tdx)) * ijx,
        ((jz - jx) * p * r + (ty + tdy)) * ijy,
        ((jx - jy) * p * q + (tz + tdz)) * ijz,
        (c1 - n1) * itau,
        (c2 - n2) * itau,
        (c3 - n3) * itau,
        (c4 - n4) * itau,
    )


@jitable
def _axpy(s, h, k):
    """``s + h·k`` on 11-tuples."""
    return (
        s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4], s[5] + h * k[5],
        s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10],
    )  # fmt: skip


@jitable
def _rk4_substep(s, u, pl, geo, h):
    """One RK4 step of ``h`` [s] with inputs held, then quaternion renormalization."""
    k1 = _deriv(s, u, pl, geo)
    k2 = _deriv(_axpy(s, 0.5 * h, k1), u, pl, geo)
    k3 = _deriv(_axpy(s, 0.5 * h, k2), u, pl, geo)
    k4 = _deriv(_axpy(s, h, k3), u, pl, geo)
    w = h / 6.0
    qw = s[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    qx = s[1] + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    qy = s[2] + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    qz = s[3] + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    inv = 1.0 / np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (
        qw * inv, qx * inv, qy * inv, qz * inv,
        s[4] + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        s[5] + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        s[6] + w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
        s[7] + w * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
        s[8] + w * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
        s[9] + w * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
        s[10] + w * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
    )  # fmt: skip


@jitable
def _mix_rotor(w0, w1, w2, w3, a0, a1, a2, a3, lo2, hi2):
    """One rotor's speed command [rpm] from the wrench (T, τx, τy, τz) and its row of B⁻¹, n² clipped."""
    return np.sqrt(clamp(w0 * a0 + w1 * a1 + w2 * a2 + w3 * a3, lo2, hi2))


@jitable
def _quat_to_euler(qw, qx, qy, qz):
    roll = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = np.arcsin(clamp(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@jitable
def _euler_to_quat(roll, pitch, yaw):
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@jitable
def _euler_rates_to_body(roll, pitch, droll, dpitch, dyaw):
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    return droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw


# ======================================================================================================
# Public batched functions (numpy form of the helpers above)
# ======================================================================================================
def _cols(a: np.ndarray) -> tuple:
    return tuple(a[:, j] for j in range(a.shape[1]))


def _plant_tuples(plant: Plant) -> tuple[tuple, tuple]:
    j = np.asarray(plant.inertia, dtype=float)
    inv_j, inv_tau = 1.0 / j, 1.0 / np.asarray(plant.motor_tau, dtype=float)
    pl = (*_cols(j), *_cols(inv_j), inv_tau, *_cols(plant.thrust_coef), *_cols(plant.drag_coef))
    geo = (*plant.rotor_x, *plant.rotor_y, *plant.rotor_spin)
    return pl, geo


def rotor_wrench(n: np.ndarray, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Total thrust [N] (N,) and body torque [N·m] (N, 3) produced by rotor speeds ``n`` [rpm] (N, 4)."""
    _, geo = _plant_tuples(plant)
    thrust, tx, ty, tz = _wrench(*_cols(n), _cols(plant.thrust_coef), _cols(plant.drag_coef), geo)
    return thrust, np.stack((tx, ty, tz), axis=1)


def derivative(x: np.ndarray, n_cmd: np.ndarray, tau_d: np.ndarray, plant: Plant) -> np.ndarray:
    """Time derivative of the state ``x`` (N, 11) for rotor commands ``n_cmd`` [rpm] (N, 4) and
    disturbance torque ``tau_d`` [N·m] (N, 3)."""
    pl, geo = _plant_tuples(plant)
    return np.stack(_deriv(_cols(x), (*_cols(n_cmd), *_cols(tau_d)), pl, geo), axis=1)


def rk4_step(x: np.ndarray, n_cmd: np.ndarray, tau_d: np.ndarray, plant: Plant, dt: float, substeps: int) -> np.ndarray:
    """Advance ``x`` by ``substeps`` RK4 steps of ``dt`` [s] each, inputs held constant. Returns a new array."""
    pl, geo = _plant_tuples(plant)
    u = (*_cols(n_cmd), *_cols(np.asarray(tau_d, dtype=float)))
    s = _cols(np.asarray(x, dtype=float))
    for _ in range(substeps):
        s = _rk4_substep(s, u, pl, geo, dt)
    return np.stack(s, axis=1)


def mix(
    torque_cmd: np.ndarray, thrust: float, allocation_inverse: np.ndarray, rpm_min: float, rpm_max: float
) -> np.ndarray:
    """Rotor speed commands [rpm] (N, 4) for body torques ``torque_cmd`` [N·m] (N, 3) at collective
    ``thrust`` [N], through the nominal allocation inverse.

    Saturation: each rotor's n² is clipped to [rpm_min², rpm_max²] independently, so a demand beyond the
    rotors' reach is delivered distorted (as on a real airframe without a desaturating mixer).
    """
    t = np.asarray(torque_cmd, dtype=float)
    w0 = np.full(t.shape[0], float(thrust))
    a = allocation_inverse
    cols = [
        _mix_rotor(w0, t[:, 0], t[:, 1], t[:, 2], a[r, 0], a[r, 1], a[r, 2], a[r, 3], rpm_min**2, rpm_max**2)
        for r in range(4)
    ]
    return np.stack(cols, axis=1)


# ---- attitude representations --------------------------------------------------------------------------
def quat_to_euler(quat: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (φ, θ, ψ) [rad] (N, 3) of unit quaternions (N, 4); θ ∈ [−π/2, π/2], φ, ψ ∈ (−π, π]."""
    return np.stack(_quat_to_euler(*_cols(np.asarray(quat, dtype=float))), axis=1)


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4) of ZYX Euler angles (φ, θ, ψ) [rad] (N, 3)."""
    e = np.asarray(euler, dtype=float)
    return np.stack(_euler_to_quat(e[:, 0], e[:, 1], e[:, 2]), axis=1)


def euler_rates_to_body_rates(euler: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r) [rad/s] that produce ZYX Euler-angle rates at attitude ``euler`` (both (N, 3))."""
    e, r = np.asarray(euler, dtype=float), np.asarray(euler_rates, dtype=float)
    return np.stack(_euler_rates_to_body(e[:, 0], e[:, 1], r[:, 0], r[:, 1], r[:, 2]), axis=1)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles [rad] to (−π, π]."""
    return wrap(angle)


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
