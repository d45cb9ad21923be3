"""The task kernel: one control step of the attitude task (mix → RK4 substeps → Euler angles → reference →
errors → reward terms → termination → observation) for the rows ``i`` of packed per-env arrays.

Written once as :func:`~quad_attitude_env.jit.jitable` functions of one env's scalars, indexed by ``i``; the
same source runs two ways (the *backend*, :func:`kernels`):

- ``"numpy"``: ``i`` is an integer index array of the rows to step, so every scalar expression is a
  vectorized numpy operation over those rows; for a few rows (the single env) ``i`` is an int and the
  expressions are numpy scalar operations;
- ``"numba"``: a small driver compiled with ``numba.njit(cache=True)`` loops over the rows with a scalar ``i``.

Both backends agree to rounding (tests/test_dynamics_backends.py); within a backend results do not depend on
the batch size or on which rows are stepped together, so a vector env reproduces the single env exactly.

Packed arrays and their layouts (:class:`~quad_attitude_env.layout.Layout`, one declaration each):

- ``c`` (:data:`CONST`): the scenario's constants, built by :class:`~quad_attitude_env.task.AttitudeTask`;
- ``model[i]`` (:data:`MODEL`): env ``i``'s per-episode constants, then its reference from :data:`REFERENCE` on;
- ``z[i]`` (:data:`FILTER`): env ``i``'s filter state (the gust), advanced by the kernel;
- ``key[i]`` (uint64): env ``i``'s episode key; every per-step noise value is
  :func:`~quad_attitude_env.noise.normal_pair` of (key, step, pair), nothing per-step is stored;
- ``out[i]`` (:data:`OUT`): the outputs of one step (decoded by name, :meth:`Layout.views`);
- ``obs[i]`` (:data:`OBS`): the observation (float32).
"""

from __future__ import annotations

import numpy as np

from .dynamics import _euler_rates_to_body, _mix_rotor, _quat_to_euler, _rk4_substep, _wrench
from .jit import BACKENDS, clamp, jitable, njit, select, wrap
from .layout import Layout
from .noise import PAIR_SENSOR, PAIR_TORQUE, normal_pair

OBS = Layout(
    "Obs",
    [("angles", 3), ("rates", 3), ("ref_angles", 3), ("ref_rates", 3), ("angle_error", 3), ("prev_action", 3),
     ("time", 1)],
)  # fmt: skip
"""Observation vector (see :data:`quad_attitude_env.task.OBS_SLICES` for units)."""

CONST = Layout(
    "Const",
    [
        ("torque_scale", 3),  # torque [N·m] per unit action
        ("allocation_inverse", 16),  # B⁻¹, row-major
        ("thrust", 1),  # collective thrust [N]
        ("n2_min", 1),  # rpm_min² (mixer clip)
        ("n2_max", 1),  # rpm_max²
        ("physics_dt", 1),  # RK4 step [s]
        ("substeps", 1),
        ("dt", 1),  # control step [s]
        ("rotor_geometry", 12),  # rotor x (4) [m], rotor y (4) [m], spin sign (4)
        ("alive", 1),
        ("angle_scale", 1),
        ("rate_weight", 1),
        ("effort_weight", 1),
        ("smoothness_weight", 1),
        ("crash_penalty", 1),
        ("max_tilt", 1),  # [rad]
        ("obs_low", OBS.width),
        ("obs_high", OBS.width),
        ("ref_components", 1),  # sinusoid components per axis
        ("torque_noise_std", 3),  # white disturbance torque [N·m]
        ("gust_std", 3),  # stationary gust torque std [N·m]
        ("gust_decay", 1),  # exp(−dt/τ)
        ("gust_drive", 1),  # √(1 − decay²)
        ("sensor_std", 6),  # angles [rad], rates [rad/s]
        ("sensor_noise_on", 1),  # 0: skip the sensor-noise hashes
    ],
)
"""Scenario constants ``c``."""

MODEL = Layout(
    "Model",
    [
        ("inertia", 3),  # [kg·m²]
        ("inv_inertia", 3),  # [1/(kg·m²)]
        ("inv_motor_tau", 1),  # [1/s]
        ("thrust_coef", 4),  # [N/rpm²]
        ("drag_coef", 4),  # [N·m/rpm²]
        ("sinusoid_amplitude", 3),  # [N·m]
        ("sinusoid_omega", 3),  # [rad/s]
        ("sinusoid_phase", 3),  # [rad]
        ("sensor_bias", 6),  # angles [rad], rates [rad/s]
    ],
)
"""Per-env model row: the episode's constants (plant draw, sinusoid torque, sensor biases), followed (from
:data:`REFERENCE`) by the reference's packed coefficients (amplitude, omega and phase, each (3, K) row-major:
9K values)."""
REFERENCE = MODEL.width
"""Offset of the reference coefficients in a model row."""

REWARD_TERMS = ("alive", "tracking", "rate", "effort", "smoothness", "crash")
OUT = Layout(
    "Out",
    [
        ("euler", 3),
        ("rates", 3),
        ("quaternion", 4),
        ("reference", 3),
        ("reference_rates", 3),
        ("angle_error", 3),
        ("torque", 3),
        ("torque_cmd", 3),
        ("rotor_rpm", 4),
        ("rotor_rpm_cmd", 4),
        ("disturbance_torque", 3),
        ("time", 1),
        ("nonfinite", 1),
        ("tilted", 1),
        *[(f"reward_{term}", 1) for term in REWARD_TERMS],
        ("reward", 1),
        ("terminated", 1),
    ],
)
"""Outputs of one step."""

FILTER = Layout("Filter", [("gust", 3)])
"""Per-env filter state ``z[i]``: the gust torque of the last step [N·m]."""

_C, _M, _O, _B, _Z = CONST.at, MODEL.at, OUT.at, OBS.at, FILTER.at


@jitable
def _sensor_error(i, key, kk, model, c):
    """Measurement error (φ, θ, ψ [rad], p, q, r [rad/s]) at step ``kk``: bias + std · N(0, 1)."""
    b, sd = _M.sensor_bias, _C.sensor_std
    e0, e1, e2 = model[i, b], model[i, b + 1], model[i, b + 2]
    e3, e4, e5 = model[i, b + 3], model[i, b + 4], model[i, b + 5]
    if c[_C.sensor_noise_on] != 0.0:
        z0, z1 = normal_pair(key[i], kk, PAIR_SENSOR)
        z2, z3 = normal_pair(key[i], kk, PAIR_SENSOR + 1)
        z4, z5 = normal_pair(key[i], kk, PAIR_SENSOR + 2)
        e0, e1, e2 = e0 + c[sd] * z0, e1 + c[sd + 1] * z1, e2 + c[sd + 2] * z2
        e3, e4, e5 = e3 + c[sd + 3] * z3, e4 + c[sd + 4] * z4, e5 + c[sd + 5] * z5
    return e0, e1, e2, e3, e4, e5


@jitable
def _disturbance_torque(i, key, kk, z, model, c):
    """Disturbance torque [N·m] held over step ``kk``: sinusoid + white noise + gust; advances the gust state
    ``z[i]`` (first-order Gauss–Markov, started from its stationary distribution at ``kk = 0``)."""
    t = kk * c[_C.dt]
    ma, mw, mp = _M.sinusoid_amplitude, _M.sinusoid_omega, _M.sinusoid_phase
    w0, w1 = normal_pair(key[i], kk, PAIR_TORQUE)
    w2, g0 = normal_pair(key[i], kk, PAIR_TORQUE + 1)
    g1, g2 = normal_pair(key[i], kk, PAIR_TORQUE + 2)
    sd, gs, zg = _C.torque_noise_std, _C.gust_std, _Z.gust
    first = kk == 0
    a, b = c[_C.gust_decay], c[_C.gust_drive]
    gust0 = select(first, c[gs] * g0, a * z[i, zg] + b * c[gs] * g0)
    gust1 = select(first, c[gs + 1] * g1, a * z[i, zg + 1] + b * c[gs + 1] * g1)
    gust2 = select(first, c[gs + 2] * g2, a * z[i, zg + 2] + b * c[gs + 2] * g2)
    z[i, zg], z[i, zg + 1], z[i, zg + 2] = gust0, gust1, gust2
    return (
        model[i, ma] * np.sin(model[i, mw] * t + model[i, mp]) + c[sd] * w0 + gust0,
        model[i, ma + 1] * np.sin(model[i, mw + 1] * t + model[i, mp + 1]) + c[sd + 1] * w1 + gust1,
        model[i, ma + 2] * np.sin(model[i, mw + 2] * t + model[i, mp + 2]) + c[sd + 2] * w2 + gust2,
    )


@jitable
def _reference_axis(i, model, t, j, nk):
    """Reference angle [rad] and Euler-angle rate [rad/s] of axis ``j`` at time ``t`` [s]."""
    base = REFERENCE + j * nk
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
    nk = int(c[_C.ref_components])
    r0, d0 = _reference_axis(i, model, t, 0, nk)
    r1, d1 = _reference_axis(i, model, t, 1, nk)
    r2, d2 = _reference_axis(i, model, t, 2, nk)
    return (r0, r1, r2), (d0, d1, d2)


@jitable
def _write_obs(i, obs, euler, rates, ref, ref_rate, prev, t, err, c):
    """Observation row ``i`` at time ``t`` from true Euler angles and rates and the measurement error ``err``."""
    a0 = wrap(euler[0] + err[0])
    a1 = wrap(euler[1] + err[1])
    a2 = wrap(euler[2] + err[2])
    lo, hi = _C.obs_low, _C.obs_high
    _put(obs, i, _B.angles, a0, lo, hi, c)
    _put(obs, i, _B.angles + 1, a1, lo, hi, c)
    _put(obs, i, _B.angles + 2, a2, lo, hi, c)
    _put(obs, i, _B.rates, rates[0] + err[3], lo, hi, c)
    _put(obs, i, _B.rates + 1, rates[1] + err[4], lo, hi, c)
    _put(obs, i, _B.rates + 2, rates[2] + err[5], lo, hi, c)
    _put(obs, i, _B.ref_angles, wrap(ref[0]), lo, hi, c)
    _put(obs, i, _B.ref_angles + 1, wrap(ref[1]), lo, hi, c)
    _put(obs, i, _B.ref_angles + 2, wrap(ref[2]), lo, hi, c)
    _put(obs, i, _B.ref_rates, ref_rate[0], lo, hi, c)
    _put(obs, i, _B.ref_rates + 1, ref_rate[1], lo, hi, c)
    _put(obs, i, _B.ref_rates + 2, ref_rate[2], lo, hi, c)
    _put(obs, i, _B.angle_error, wrap(ref[0] - a0), lo, hi, c)
    _put(obs, i, _B.angle_error + 1, wrap(ref[1] - a1), lo, hi, c)
    _put(obs, i, _B.angle_error + 2, wrap(ref[2] - a2), lo, hi, c)
    _put(obs, i, _B.prev_action, prev[0], lo, hi, c)
    _put(obs, i, _B.prev_action + 1, prev[1], lo, hi, c)
    _put(obs, i, _B.prev_action + 2, prev[2], lo, hi, c)
    _put(obs, i, _B.time, t, lo, hi, c)


@jitable
def _put(obs, i, j, value, lo, hi, c):
    """``obs[i, j] = value`` clipped to the observation bounds of component ``j``."""
    obs[i, j] = clamp(value, c[lo + j], c[hi + j])


@jitable
def env_observe(i, x, prev, k, key, model, c, obs):
    """Observation of rows ``i`` after ``k[i]`` control steps, written to ``obs[i]`` (float32)."""
    kk = k[i]
    t = kk * c[_C.dt]
    euler = _quat_to_euler(x[i, 0], x[i, 1], x[i, 2], x[i, 3])
    ref, ref_rate = _reference(i, model, t, c)
    err = _sensor_error(i, key, kk, model, c)
    _write_obs(i, obs, euler, (x[i, 4], x[i, 5], x[i, 6]), ref, ref_rate, (prev[i, 0], prev[i, 1], prev[i, 2]),
               t, err, c)  # fmt: skip


@jitable
def env_step(i, x, z, prev, act, k, key, model, c, out, obs):
    """One control step of rows ``i``: updates ``x[i]``, ``z[i]`` (filter state), ``prev[i]`` (the clipped
    action) and ``k[i]`` in place, writes the step's outputs to ``out[i]`` (layout :data:`OUT`) and the
    observation at ``k + 1`` to ``obs[i]``. ``act`` is the raw (finite) normalized action, clipped here to [−1, 1]."""
    kk = k[i]
    a0, a1, a2 = clamp(act[i, 0], -1.0, 1.0), clamp(act[i, 1], -1.0, 1.0), clamp(act[i, 2], -1.0, 1.0)
    p0, p1, p2 = prev[i, 0], prev[i, 1], prev[i, 2]
    ts = _C.torque_scale
    tc0, tc1, tc2 = a0 * c[ts], a1 * c[ts + 1], a2 * c[ts + 2]

    # mixer (nominal allocation, per-rotor saturation)
    w0 = c[_C.thrust]
    lo2, hi2 = c[_C.n2_min], c[_C.n2_max]
    ai = _C.allocation_inverse
    n1 = _mix_rotor(w0, tc0, tc1, tc2, c[ai], c[ai + 1], c[ai + 2], c[ai + 3], lo2, hi2)
    n2 = _mix_rotor(w0, tc0, tc1, tc2, c[ai + 4], c[ai + 5], c[ai + 6], c[ai + 7], lo2, hi2)
    n3 = _mix_rotor(w0, tc0, tc1, tc2, c[ai + 8], c[ai + 9], c[ai + 10], c[ai + 11], lo2, hi2)
    n4 = _mix_rotor(w0, tc0, tc1, tc2, c[ai + 12], c[ai + 13], c[ai + 14], c[ai + 15], lo2, hi2)
    td0, td1, td2 = _disturbance_torque(i, key, kk, z, model, c)

    # physics
    mj, mi, mct, mcm = _M.inertia, _M.inv_inertia, _M.thrust_coef, _M.drag_coef
    pl = (
        model[i, mj], model[i, mj + 1], model[i, mj + 2],
        model[i, mi], model[i, mi + 1], model[i, mi + 2], model[i, _M.inv_motor_tau],
        model[i, mct], model[i, mct + 1], model[i, mct + 2], model[i, mct + 3],
        model[i, mcm], model[i, mcm + 1], model[i, mcm + 2], model[i, mcm + 3],
    )  # fmt: skip
    g = _C.rotor_geometry
    geo = (
        c[g], c[g + 1], c[g + 2], c[g + 3], c[g + 4], c[g + 5],
        c[g + 6], c[g + 7], c[g + 8], c[g + 9], c[g + 10], c[g + 11],
    )  # fmt: skip
    u = (n1, n2, n3, n4, td0, td1, td2)
    s = (
        x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], x[i, 6], x[i, 7], x[i, 8], x[i, 9], x[i, 10],
    )  # fmt: skip
    h = c[_C.physics_dt]
    for _ in range(int(c[_C.substeps])):
        s = _rk4_substep(s, u, pl, geo, h)
    k1 = kk + 1
    t = k1 * c[_C.dt]

    # task: errors, termination, reward (on the true state)
    roll, pitch, yaw = _quat_to_euler(s[0], s[1], s[2], s[3])
    ref, ref_rate = _reference(i, model, t, c)
    e0, e1, e2 = wrap(ref[0] - roll), wrap(ref[1] - pitch), wrap(ref[2] - yaw)
    b0, b1, b2 = _euler_rates_to_body(roll, pitch, ref_rate[0], ref_rate[1], ref_rate[2])
    re0, re1, re2 = b0 - s[4], b1 - s[5], b2 - s[6]
    finite = np.isfinite(s[0])
    for j in range(1, 11):
        finite = finite & np.isfinite(s[j])
    tilt = c[_C.max_tilt]
    tilted = (np.abs(roll) > tilt) | (np.abs(pitch) > tilt)
    terminated = np.logical_not(finite) | tilted
    crash = c[_C.crash_penalty]
    r_alive = c[_C.alive] + 0.0 * t
    r_track = -(np.abs(e0) + np.abs(e1) + np.abs(e2)) / c[_C.angle_scale]
    r_rate = -c[_C.rate_weight] * (np.abs(re0) + np.abs(re1) + np.abs(re2))
    r_effort = -c[_C.effort_weight] * (a0 * a0 + a1 * a1 + a2 * a2)
    r_smooth = -c[_C.smoothness_weight] * ((a0 - p0) * (a0 - p0) + (a1 - p1) * (a1 - p1) + (a2 - p2) * (a2 - p2))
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
    _put3(out, i, _O.euler, roll, pitch, yaw)
    _put3(out, i, _O.rates, s[4], s[5], s[6])
    _put3(out, i, _O.quaternion, s[0], s[1], s[2])
    out[i, _O.quaternion + 3] = s[3]
    _put3(out, i, _O.reference, ref[0], ref[1], ref[2])
    _put3(out, i, _O.reference_rates, ref_rate[0], ref_rate[1], ref_rate[2])
    _put3(out, i, _O.angle_error, e0, e1, e2)
    _put3(out, i, _O.torque, tq0, tq1, tq2)
    _put3(out, i, _O.torque_cmd, tc0, tc1, tc2)
    _put3(out, i, _O.rotor_rpm, s[7], s[8], s[9])
    out[i, _O.rotor_rpm + 3] = s[10]
    _put3(out, i, _O.rotor_rpm_cmd, n1, n2, n3)
    out[i, _O.rotor_rpm_cmd + 3] = n4
    _put3(out, i, _O.disturbance_torque, td0, td1, td2)
    out[i, _O.time] = t
    out[i, _O.nonfinite] = select(finite, 0.0, 1.0)
    out[i, _O.tilted] = select(tilted, 1.0, 0.0)
    out[i, _O.reward_alive] = r_alive
    out[i, _O.reward_tracking] = r_track
    out[i, _O.reward_rate] = r_rate
    out[i, _O.reward_effort] = r_effort
    out[i, _O.reward_smoothness] = r_smooth
    out[i, _O.reward_crash] = r_crash
    out[i, _O.reward] = reward
    out[i, _O.terminated] = select(terminated, 1.0, 0.0)
    err = _sensor_error(i, key, k1, model, c)
    _write_obs(i, obs, (roll, pitch, yaw), (s[4], s[5], s[6]), ref, ref_rate, (a0, a1, a2), t, err, c)


@jitable
def _put3(out, i, j, v0, v1, v2):
    out[i, j] = v0
    out[i, j + 1] = v1
    out[i, j + 2] = v2


# ---- drivers ---------------------------------------------------------------------------------------------
SCALAR_ROWS = 4
"""numpy backend: up to this many rows are stepped one at a time with a scalar index (numpy scalars are ~6×
faster than 1-element arrays; same operations, bit-identical results), more as one vectorized call."""


def _step_rows_numpy(rows, x, z, prev, act, k, key, model, c, out, obs):
    if not np.all(np.isfinite(act[rows])):
        return False
    # a diverging state is detected and reported; the noise hash wraps around uint64 on purpose
    with np.errstate(over="ignore", invalid="ignore"):
        if rows.shape[0] <= SCALAR_ROWS:
            for i in rows.tolist():
                env_step(i, x, z, prev, act, k, key, model, c, out, obs)
        else:
            env_step(rows, x, z, prev, act, k, key, model, c, out, obs)
    return True


def _observe_rows_numpy(rows, x, prev, k, key, model, c, obs):
    with np.errstate(over="ignore"):  # the noise hash wraps around uint64 on purpose
        if rows.shape[0] <= SCALAR_ROWS:
            for i in rows.tolist():
                env_observe(i, x, prev, k, key, model, c, obs)
        else:
            env_observe(rows, x, prev, k, key, model, c, obs)


def _step_rows_loop(rows, x, z, prev, act, k, key, model, c, out, obs):
    for j in range(rows.shape[0]):
        for m in range(3):
            if not np.isfinite(act[rows[j], m]):
                return False
    for j in range(rows.shape[0]):
        env_step(rows[j], x, z, prev, act, k, key, model, c, out, obs)
    return True


def _observe_rows_loop(rows, x, prev, k, key, model, c, obs):
    for j in range(rows.shape[0]):
        env_observe(rows[j], x, prev, k, key, model, c, obs)


_KERNELS: dict[str, tuple] = {"numpy": (_step_rows_numpy, _observe_rows_numpy)}


def kernels(backend: str) -> tuple:
    """``(step_rows, observe_rows)`` drivers of ``backend`` (compiling/loading the numba ones on first use).

    ``step_rows(rows, x, z, prev, act, k, key, model, c, out, obs) -> bool`` steps the env rows
    ``rows`` (int64) in place and returns False, touching nothing, if an action of those rows is not finite.
    ``observe_rows(rows, x, prev, k, key, model, c, obs)`` writes observations.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend not in _KERNELS:
        _KERNELS[backend] = (njit(_step_rows_loop), njit(_observe_rows_loop))
    return _KERNELS[backend]
