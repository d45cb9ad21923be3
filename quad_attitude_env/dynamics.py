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
The physics and the whole per-control-step hot path of the task (mix → RK4 substeps → Euler angles →
reference → errors → reward terms → observation, :func:`env_step`) are written once, as functions of
*one env's scalars*, indexed by ``i``. The same source runs two ways (the *backend*):

- ``"numpy"``: ``i`` is an integer index array of the rows to step, so every scalar expression is a
  vectorized numpy operation over those rows (plain numpy, no compiler); for a few rows (the single env),
  ``i`` is an int and the expressions are numpy scalar operations;
- ``"numba"``: the helpers are registered with :func:`numba.extending.register_jitable` and a small driver
  compiled with ``numba.njit(cache=True)`` loops over the rows calling them with a scalar ``i``.

The public functions below (:func:`derivative`, :func:`rk4_step`, :func:`mix`, ...) are the numpy form of the
same helpers. Choose the backend with the environment variable ``QUAD_ATTITUDE_BACKEND=numpy|numba``
(default: numba when importable) or per task (``AttitudeTask(..., backend=...)``). Both backends agree to
rounding (tests/test_dynamics_backends.py); within a backend results do not depend on the batch size or on
which rows are stepped together, so a vector env reproduces the single env exactly.
"""

from __future__ import annotations

import importlib.util
import os
from typing import NamedTuple

import numpy as np

from .jit import JITABLE, clamp, jitable, select, wrap

STATE_DIM = 11
QUAT = slice(0, 4)
RATES = slice(4, 7)
ROTORS = slice(7, 11)

BACKENDS = ("numpy", "numba")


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


# ======================================================================================================
# The fused task step: one control step of the attitude task for the rows ``i`` of packed arrays
# ======================================================================================================
# Constants vector ``c`` (float64, built by AttitudeTask): offsets
C_TSCALE = 0  # 3: torque [N·m] per unit action
C_AINV = 3  # 16: allocation inverse B⁻¹, row-major
C_THRUST = 19  # collective thrust [N]
C_N2MIN = 20  # rpm_min² (mixer clip)
C_N2MAX = 21  # rpm_max²
C_PDT = 22  # RK4 step [s]
C_SUBSTEPS = 23
C_DT = 24  # control step [s]
C_GEO = 25  # 12: rotor x (4), rotor y (4), spin (4)
C_ALIVE, C_ANGLE_SCALE, C_RATE_W, C_EFFORT_W, C_SMOOTH_W, C_CRASH, C_TILT = 37, 38, 39, 40, 41, 42, 43
C_OBS_LOW = 44  # 19
C_OBS_HIGH = 63  # 19
C_K = 82  # reference components per axis
C_SIZE = 83
OBS_N = 19

# Per-env model row ``model[i]`` (float64): Jx, Jy, Jz, τ_m, c_T 1..4, c_M 1..4, then the reference's
# amplitude, omega and phase, each (3, K) row-major.
M_PLANT = 12

# Output row ``out[i]`` (float64) of one step: name -> (start, stop)
OUT_LAYOUT: dict[str, tuple[int, int]] = {
    "euler": (0, 3),
    "rates": (3, 6),
    "quaternion": (6, 10),
    "reference": (10, 13),
    "reference_rates": (13, 16),
    "angle_error": (16, 19),
    "torque": (19, 22),
    "torque_cmd": (22, 25),
    "rotor_rpm": (25, 29),
    "rotor_rpm_cmd": (29, 33),
    "disturbance_torque": (33, 36),
    "time": (36, 37),
    "nonfinite": (37, 38),
    "tilted": (38, 39),
    "reward/alive": (39, 40),
    "reward/tracking": (40, 41),
    "reward/rate": (41, 42),
    "reward/effort": (42, 43),
    "reward/smoothness": (43, 44),
    "reward/crash": (44, 45),
    "reward": (45, 46),
    "terminated": (46, 47),
}
OUT_SIZE = 47
REWARD_TERMS = ("alive", "tracking", "rate", "effort", "smoothness", "crash")


@jitable
def _reference_axis(i, model, t, j, nk):
    """Reference angle [rad] and Euler-angle rate [rad/s] of axis ``j`` at time ``t`` [s]."""
    base = M_PLANT + j * nk
    val = 0.0
    rate = 0.0
    for m in range(nk):
        amp = model[i, base + m]
        om = model[i, base + 3 * nk + m]
        arg = om * t + model[i, base + 6 * nk + m]
        val = val + amp * np.sin(arg)
        rate = rate + amp * om * np.cos(arg)
    return val, rate


@jitable
def _reference(i, model, t, c):
    nk = int(c[C_K])
    r0, d0 = _reference_axis(i, model, t, 0, nk)
    r1, d1 = _reference_axis(i, model, t, 1, nk)
    r2, d2 = _reference_axis(i, model, t, 2, nk)
    return (r0, r1, r2), (d0, d1, d2)


@jitable
def _write_obs(i, obs, euler, rates, ref, ref_rate, prev, t, kk, sensor, c):
    """Observation row ``i`` at step index ``kk`` (time ``t``) from true Euler angles and rates."""
    a0 = wrap(euler[0] + np.float64(sensor[i, kk, 0]))
    a1 = wrap(euler[1] + np.float64(sensor[i, kk, 1]))
    a2 = wrap(euler[2] + np.float64(sensor[i, kk, 2]))
    vals = (
        a0, a1, a2,
        rates[0] + np.float64(sensor[i, kk, 3]), rates[1] + np.float64(sensor[i, kk, 4]),
        rates[2] + np.float64(sensor[i, kk, 5]),
        wrap(ref[0]), wrap(ref[1]), wrap(ref[2]),
        ref_rate[0], ref_rate[1], ref_rate[2],
        wrap(ref[0] - a0), wrap(ref[1] - a1), wrap(ref[2] - a2),
        prev[0], prev[1], prev[2],
        t,
    )  # fmt: skip
    for j in range(OBS_N):
        obs[i, j] = clamp(vals[j], c[C_OBS_LOW + j], c[C_OBS_HIGH + j])


@jitable
def env_observe(i, x, prev, k, model, sensor, c, obs):
    """Observation of rows ``i`` after ``k[i]`` control steps, written to ``obs[i]`` (float32)."""
    kk = k[i]
    t = kk * c[C_DT]
    euler = _quat_to_euler(x[i, 0], x[i, 1], x[i, 2], x[i, 3])
    ref, ref_rate = _reference(i, model, t, c)
    _write_obs(i, obs, euler, (x[i, 4], x[i, 5], x[i, 6]), ref, ref_rate, (prev[i, 0], prev[i, 1], prev[i, 2]),
               t, kk, sensor, c)  # fmt: skip


@jitable
def env_step(i, x, prev, act, k, model, torque, sensor, c, out, obs):
    """One control step of rows ``i``: updates ``x[i]``, ``prev[i]`` (the clipped action) and ``k[i]`` in
    place, writes the step's outputs to ``out[i]`` (layout :data:`OUT_LAYOUT`) and the observation at
    ``k + 1`` to ``obs[i]``. ``act`` is the raw (finite) normalized action, clipped here to [−1, 1]."""
    kk = k[i]
    a0, a1, a2 = clamp(act[i, 0], -1.0, 1.0), clamp(act[i, 1], -1.0, 1.0), clamp(act[i, 2], -1.0, 1.0)
    p0, p1, p2 = prev[i, 0], prev[i, 1], prev[i, 2]
    tc0, tc1, tc2 = a0 * c[C_TSCALE], a1 * c[C_TSCALE + 1], a2 * c[C_TSCALE + 2]

    # mixer (nominal allocation, per-rotor saturation)
    w0 = c[C_THRUST]
    lo2, hi2 = c[C_N2MIN], c[C_N2MAX]
    n1 = _mix_rotor(w0, tc0, tc1, tc2, c[C_AINV], c[C_AINV + 1], c[C_AINV + 2], c[C_AINV + 3], lo2, hi2)
    n2 = _mix_rotor(w0, tc0, tc1, tc2, c[C_AINV + 4], c[C_AINV + 5], c[C_AINV + 6], c[C_AINV + 7], lo2, hi2)
    n3 = _mix_rotor(w0, tc0, tc1, tc2, c[C_AINV + 8], c[C_AINV + 9], c[C_AINV + 10], c[C_AINV + 11], lo2, hi2)
    n4 = _mix_rotor(w0, tc0, tc1, tc2, c[C_AINV + 12], c[C_AINV + 13], c[C_AINV + 14], c[C_AINV + 15], lo2, hi2)
    td0 = np.float64(torque[i, kk, 0])
    td1 = np.float64(torque[i, kk, 1])
    td2 = np.float64(torque[i, kk, 2])

    # physics
    pl = (
        model[i, 0], model[i, 1], model[i, 2], 1.0 / model[i, 0], 1.0 / model[i, 1], 1.0 / model[i, 2],
        1.0 / model[i, 3], model[i, 4], model[i, 5], model[i, 6], model[i, 7],
        model[i, 8], model[i, 9], model[i, 10], model[i, 11],
    )  # fmt: skip
    geo = (
        c[C_GEO], c[C_GEO + 1], c[C_GEO + 2], c[C_GEO + 3], c[C_GEO + 4], c[C_GEO + 5],
        c[C_GEO + 6], c[C_GEO + 7], c[C_GEO + 8], c[C_GEO + 9], c[C_GEO + 10], c[C_GEO + 11],
    )  # fmt: skip
    u = (n1, n2, n3, n4, td0, td1, td2)
    s = (
        x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], x[i, 6], x[i, 7], x[i, 8], x[i, 9], x[i, 10],
    )  # fmt: skip
    h = c[C_PDT]
    for _ in range(int(c[C_SUBSTEPS])):
        s = _rk4_substep(s, u, pl, geo, h)
    k1 = kk + 1
    t = k1 * c[C_DT]

    # task: errors, termination, reward (on the true state)
    roll, pitch, yaw = _quat_to_euler(s[0], s[1], s[2], s[3])
    ref, ref_rate = _reference(i, model, t, c)
    e0, e1, e2 = wrap(ref[0] - roll), wrap(ref[1] - pitch), wrap(ref[2] - yaw)
    b0, b1, b2 = _euler_rates_to_body(roll, pitch, ref_rate[0], ref_rate[1], ref_rate[2])
    re0, re1, re2 = b0 - s[4], b1 - s[5], b2 - s[6]
    finite = np.isfinite(s[0])
    for j in range(1, 11):
        finite = finite & np.isfinite(s[j])
    tilt = c[C_TILT]
    tilted = (np.abs(roll) > tilt) | (np.abs(pitch) > tilt)
    terminated = np.logical_not(finite) | tilted
    crash = c[C_CRASH]
    r_alive = c[C_ALIVE] + 0.0 * t
    r_track = -(np.abs(e0) + np.abs(e1) + np.abs(e2)) / c[C_ANGLE_SCALE]
    r_rate = -c[C_RATE_W] * (np.abs(re0) + np.abs(re1) + np.abs(re2))
    r_effort = -c[C_EFFORT_W] * (a0 * a0 + a1 * a1 + a2 * a2)
    r_smooth = -c[C_SMOOTH_W] * ((a0 - p0) * (a0 - p0) + (a1 - p1) * (a1 - p1) + (a2 - p2) * (a2 - p2))
    r_crash = select(terminated, -crash, 0.0)
    reward = select(finite, r_alive + r_track + r_rate + r_effort + r_smooth + r_crash, -crash)

    # keep the arrays finite for the observation; the episode is over anyway
    s = (
        select(finite, s[0], 1.0), select(finite, s[1], 0.0), select(finite, s[2], 0.0),
        select(finite, s[3], 0.0), select(finite, s[4], 0.0), select(finite, s[5], 0.0),
        select(finite, s[6], 0.0), select(finite, s[7], 0.0), select(finite, s[8], 0.0),
        select(finite, s[9], 0.0), select(finite, s[10], 0.0),
    )  # fmt: skip
    roll, pitch, yaw = select(finite, roll, 0.0), select(finite, pitch, 0.0), select(finite, yaw, 0.0)
    _, tq0, tq1, tq2 = _wrench(s[7], s[8], s[9], s[10], (pl[7], pl[8], pl[9], pl[10]), (pl[11], pl[12], pl[13], pl[14]),
                               geo)  # fmt: skip

    # write back
    for j in range(11):
        x[i, j] = s[j]
    prev[i, 0], prev[i, 1], prev[i, 2] = a0, a1, a2
    k[i] = k1
    row = (
        roll, pitch, yaw, s[4], s[5], s[6], s[0], s[1], s[2], s[3],
        ref[0], ref[1], ref[2], ref_rate[0], ref_rate[1], ref_rate[2], e0, e1, e2,
        tq0, tq1, tq2, tc0, tc1, tc2, s[7], s[8], s[9], s[10], n1, n2, n3, n4, td0, td1, td2,
        t, select(finite, 0.0, 1.0), select(tilted, 1.0, 0.0),
        r_alive, r_track, r_rate, r_effort, r_smooth, r_crash, reward, select(terminated, 1.0, 0.0),
    )  # fmt: skip
    for j in range(OUT_SIZE):
        out[i, j] = row[j]
    _write_obs(i, obs, (roll, pitch, yaw), (s[4], s[5], s[6]), ref, ref_rate, (a0, a1, a2), t, k1, sensor, c)


# ---- drivers ---------------------------------------------------------------------------------------------
SCALAR_ROWS = 4
"""numpy backend: up to this many rows are stepped one at a time with a scalar index (numpy scalars are ~6×
faster than 1-element arrays; same operations, bit-identical results), more as one vectorized call."""


def _step_rows_numpy(rows, x, prev, act, k, model, torque, sensor, c, out, obs):
    if not np.all(np.isfinite(act[rows])):
        return False
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging state is detected and reported
        if rows.shape[0] <= SCALAR_ROWS:
            for i in rows.tolist():
                env_step(i, x, prev, act, k, model, torque, sensor, c, out, obs)
        else:
            env_step(rows, x, prev, act, k, model, torque, sensor, c, out, obs)
    return True


def _observe_rows_numpy(rows, x, prev, k, model, sensor, c, obs):
    if rows.shape[0] <= SCALAR_ROWS:
        for i in rows.tolist():
            env_observe(i, x, prev, k, model, sensor, c, obs)
    else:
        env_observe(rows, x, prev, k, model, sensor, c, obs)


def _step_rows_loop(rows, x, prev, act, k, model, torque, sensor, c, out, obs):
    for j in range(rows.shape[0]):
        for m in range(3):
            if not np.isfinite(act[rows[j], m]):
                return False
    for j in range(rows.shape[0]):
        env_step(rows[j], x, prev, act, k, model, torque, sensor, c, out, obs)
    return True


def _observe_rows_loop(rows, x, prev, k, model, sensor, c, obs):
    for j in range(rows.shape[0]):
        env_observe(rows[j], x, prev, k, model, sensor, c, obs)


_KERNELS: dict[str, tuple] = {"numpy": (_step_rows_numpy, _observe_rows_numpy)}


def numba_available() -> bool:
    return importlib.util.find_spec("numba") is not None


def default_backend() -> str:
    """``$QUAD_ATTITUDE_BACKEND`` if set, else ``"numba"`` when numba is importable, else ``"numpy"``."""
    name = os.environ.get("QUAD_ATTITUDE_BACKEND", "").strip().lower()
    if name:
        if name not in BACKENDS:
            raise ValueError(f"QUAD_ATTITUDE_BACKEND must be one of {BACKENDS}, got {name!r}")
        return name
    return "numba" if numba_available() else "numpy"


def kernels(backend: str) -> tuple:
    """``(step_rows, observe_rows)`` drivers of ``backend`` (compiling/loading the numba ones on first use).

    ``step_rows(rows, x, prev, act, k, model, torque, sensor, c, out, obs) -> bool`` steps the env rows
    ``rows`` (int64) in place and returns False, touching nothing, if an action of those rows is not finite.
    ``observe_rows(rows, x, prev, k, model, sensor, c, obs)`` writes observations.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend not in _KERNELS:
        import numba
        from numba.extending import overload, register_jitable

        @overload(select)
        def _select_scalar(cond, a, b):
            def impl(cond, a, b):
                return a if cond else b

            return impl

        for fn in JITABLE:
            register_jitable(fn)
        _KERNELS[backend] = (
            numba.njit(cache=True)(_step_rows_loop),
            numba.njit(cache=True)(_observe_rows_loop),
        )
    return _KERNELS[backend]


# ---- the gust filter (reset-time hot spot) ---------------------------------------------------------------
def _gauss_markov_loop(white, a, b, out):
    for i in range(white.shape[0]):
        for j in range(white.shape[2]):
            out[i, 0, j] = white[i, 0, j]
        for k in range(1, white.shape[1]):
            for j in range(white.shape[2]):
                out[i, k, j] = a * out[i, k - 1, j] + b * white[i, k, j]


_GM: dict[str, object] = {}


def gauss_markov(white: np.ndarray, a: float, b: float, backend: str | None = None) -> np.ndarray:
    """``out[:, 0] = white[:, 0]``, ``out[:, k] = a·out[:, k−1] + b·white[:, k]`` along axis 1 of ``white``
    (N, T, M) float64: bit-identical to the numpy recursion, compiled under the numba backend (the numpy
    loop over T costs ~1 ms per reset)."""
    backend = default_backend() if backend is None else backend
    white = np.ascontiguousarray(white, dtype=np.float64)
    out = np.empty_like(white)
    if backend == "numpy":
        out[:, 0] = white[:, 0]
        for k in range(1, white.shape[1]):
            out[:, k] = a * out[:, k - 1] + b * white[:, k]
        return out
    if "numba" not in _GM:
        import numba

        _GM["numba"] = numba.njit(cache=True)(_gauss_markov_loop)
    _GM["numba"](white, float(a), float(b), out)
    return out
