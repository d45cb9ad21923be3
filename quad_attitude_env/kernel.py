"""The task kernel: the start of an episode (per-episode constants from uniforms) and one control step of the
attitude task (mix → actuation delay → RK4 substeps → Euler angles → reference → errors → reward terms →
termination → sensing delay → observation) for the rows ``i`` of packed per-env arrays.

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
- ``z[i]`` (:data:`FILTER`): env ``i``'s filter state (the latency ring buffers, the models' states), advanced
  by the kernel;
- ``key[i]`` (uint64): env ``i``'s episode key; every per-step noise value is
  :func:`~quad_attitude_env.noise.normal_pair` of (key, step, pair), nothing per-step is stored;
- ``out[i]`` (:data:`OUT`): the outputs of one step (decoded by name, :meth:`Layout.views`);
- ``obs[i]`` (:data:`OBS`): the observation (float32).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .dynamics import _euler_rates_to_body, _euler_to_quat, _mix_rotor, _quat_to_euler, _rk4_substep, _wrench
from .jit import any_, clamp, jitable, njit, select, wrap
from .layout import Layout
from .noise import PAIR_SENSOR, normal_pair
from .references import reference_at

OBS = Layout(
    "Obs",
    [("angles", 3), ("rates", 3), ("ref_angles", 3), ("ref_rates", 3), ("angle_error", 3), ("prev_action", 3),
     ("time", 1)],
)  # fmt: skip
"""Observation vector (see :data:`quad_attitude_env.task.OBS_SLICES` for units)."""


# ---- reward terms: each is ``term(w, e, re, a, p, terminated, t)`` of its weight ``w`` (a field of
# :class:`~quad_attitude_env.scenarios.RewardConfig`), the angle errors ``e`` [rad] and body-rate errors ``re``
# [rad/s] (3 each), the clipped action ``a`` and the previous one ``p``, termination and the time ``t`` [s]
@jitable
def reward_alive(w, e, re, a, p, terminated, t):
    return w + 0.0 * t


@jitable
def reward_tracking(w, e, re, a, p, terminated, t):
    return -(np.abs(e[0]) + np.abs(e[1]) + np.abs(e[2])) / w  # w: the summed error that cancels "alive"


@jitable
def reward_rate(w, e, re, a, p, terminated, t):
    return -w * (np.abs(re[0]) + np.abs(re[1]) + np.abs(re[2]))


@jitable
def reward_effort(w, e, re, a, p, terminated, t):
    return -w * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jitable
def reward_smoothness(w, e, re, a, p, terminated, t):
    return -w * ((a[0] - p[0]) * (a[0] - p[0]) + (a[1] - p[1]) * (a[1] - p[1]) + (a[2] - p[2]) * (a[2] - p[2]))


@jitable
def reward_crash(w, e, re, a, p, terminated, t):
    return select(terminated, -w, 0.0)


REWARDS = (
    ("alive", reward_alive, "alive"),
    ("tracking", reward_tracking, "angle_scale"),
    ("rate", reward_rate, "rate_weight"),
    ("effort", reward_effort, "effort_weight"),
    ("smoothness", reward_smoothness, "smoothness_weight"),
    ("crash", reward_crash, "crash_penalty"),
)
"""The reward table: (term name, term function, its weight's field of ``RewardConfig``); the reward is the sum
of the terms in this order, each reported as ``reward/<name>``. A new term is one function and one line here
(and its weight's field in ``RewardConfig``)."""
REWARD_TERMS = tuple(name for name, _, _ in REWARDS)
REWARD_WEIGHTS = tuple(weight for _, _, weight in REWARDS)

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
        ("reward_weights", len(REWARDS)),  # RewardConfig's fields of REWARD_WEIGHTS
        ("max_tilt", 1),  # [rad]
        ("max_rate", 1),  # [rad/s] true body-rate norm beyond which the episode ends ("spin")
        ("obs_low", OBS.width),
        ("obs_high", OBS.width),
        ("sensor_std", 6),  # angles [rad], rates [rad/s]
        ("sensor_noise_on", 1),  # 0: skip the sensor-noise hashes
        # latency ring buffers in the filter state z (sizes from the scenario's largest latency)
        ("command_ring", 1),  # offset of the rotor-command ring, command_slots × 4 [rpm]
        ("command_slots", 1),
        ("measurement_ring", 1),  # offset of the measurement ring, measurement_slots × 6
        ("measurement_slots", 1),
        # episode start: the scenario's draw ranges (per-episode constants from uniforms, start_episode)
        ("nominal_inertia", 3),  # [kg·m²] centre of the draw (nominal · inertia_scale)
        ("nominal_motor_tau", 1),  # [s]
        ("nominal_thrust_coef", 1),  # [N/rpm²] centre of the draw (nominal · thrust_coef_scale)
        ("nominal_drag_coef", 1),  # [N·m/rpm²]
        ("parameter_spread", 6),  # Jx, Jy, Jz, c_T, c_M, τ_m relative spreads (0 when off)
        ("failure_probability", 1),  # 0 when off
        ("failure_effectiveness", 2),  # low, high
        ("sensor_bias_scale", 6),  # angles [rad], rates [rad/s] (0 when off)
        ("initial_random", 1),  # 1: reference + offset, 0: fixed
        ("initial_angles", 3),  # fixed [rad]
        ("initial_rates", 3),  # fixed [rad/s]
        ("initial_angle_offset", 1),  # [rad]
        ("initial_rate_range", 1),  # [rad/s]
        ("hover_rpm", 1),
        ("actuation_latency", 2),  # range [substeps]
        ("sensing_latency", 2),  # range [substeps]
    ],
)
"""Scenario constants ``c``; the registered models' blocks follow (:func:`quad_attitude_env.models.c_blocks`)."""

MODEL = Layout(
    "Model",
    [
        ("inertia", 3),  # [kg·m²]
        ("inv_inertia", 3),  # [1/(kg·m²)]
        ("inv_motor_tau", 1),  # [1/s]
        ("thrust_coef", 4),  # [N/rpm²]
        ("drag_coef", 4),  # [N·m/rpm²]
        ("sensor_bias", 6),  # angles [rad], rates [rad/s]
        ("actuation_delay", 1),  # [physics substeps]
        ("sensing_delay", 1),  # [physics substeps]
    ],
)
"""Per-env model row: the episode's constants (plant draw, sensor biases, latencies), followed (from
:data:`REFERENCE`) by the reference's packed row (:meth:`~quad_attitude_env.references.ReferenceConfig.sample_row`,
evaluated by :func:`~quad_attitude_env.references.reference_at`), then the registered models' per-episode
constants (:mod:`quad_attitude_env.models`)."""
REFERENCE = MODEL.width
"""Offset of the reference's packed row in a model row."""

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
        ("spinning", 1),
        *[(f"reward_{term}", 1) for term in REWARD_TERMS],
        ("reward", 1),
        ("terminated", 1),
    ],
)
"""Outputs of one step."""

FILTER = Layout("Filter", [])
"""Per-env filter state ``z[i]``: (from ``FILTER.width``) the latency rings: the rotor commands of the last
``command_slots`` control steps [rpm] and the measurements (φ, θ, ψ [rad], p, q, r [rad/s], noise included)
of the last ``measurement_slots`` steps; then the registered models' states (:mod:`quad_attitude_env.models`)."""

DRAWS = Layout(
    "Draws",
    [
        ("initial_offset", 6),  # roll, pitch, yaw offsets, p, q, r
        ("plant", 6),  # Jx, Jy, Jz, c_T, c_M, τ_m factors
        ("rotor_failure", 3),  # hit, rotor, effectiveness
        ("sensor_bias", 6),
        ("latency", 2),  # actuation, sensing
    ],
)
"""The per-episode uniforms each env draws at reset (after its reference and key), by name, the same count
whatever is enabled, so switching an effect on or off or changing a range never shifts another draw. The
registered models (:mod:`quad_attitude_env.models`) draw theirs from their own streams instead."""
UNIFORMS = DRAWS.width

_C, _M, _O, _B, _D = CONST.at, MODEL.at, OUT.at, OBS.at, DRAWS.at


@jitable
def _sensor_error(i, key, m, model, c):
    """Measurement error (φ, θ, ψ [rad], p, q, r [rad/s]) at physics substep ``m`` of the episode:
    bias + std · N(0, 1)."""
    b, sd = _M.sensor_bias, _C.sensor_std
    e0, e1, e2 = model[i, b], model[i, b + 1], model[i, b + 2]
    e3, e4, e5 = model[i, b + 3], model[i, b + 4], model[i, b + 5]
    if c[_C.sensor_noise_on] != 0.0:
        z0, z1 = normal_pair(key[i], m, PAIR_SENSOR)
        z2, z3 = normal_pair(key[i], m, PAIR_SENSOR + 1)
        z4, z5 = normal_pair(key[i], m, PAIR_SENSOR + 2)
        e0, e1, e2 = e0 + c[sd] * z0, e1 + c[sd + 1] * z1, e2 + c[sd + 2] * z2
        e3, e4, e5 = e3 + c[sd + 3] * z3, e4 + c[sd + 4] * z4, e5 + c[sd + 5] * z5
    return e0, e1, e2, e3, e4, e5


@jitable
def _measure(i, key, m, euler, rates, model, c):
    """The measurement (φ, θ, ψ wrapped [rad], p, q, r [rad/s]) of true Euler angles and body rates at physics
    substep ``m``: truth + bias + noise; non-finite truth reads as 0 (the episode terminates anyway)."""
    e = _sensor_error(i, key, m, model, c)
    return (
        wrap(select(np.isfinite(euler[0]), euler[0], 0.0) + e[0]),
        wrap(select(np.isfinite(euler[1]), euler[1], 0.0) + e[1]),
        wrap(select(np.isfinite(euler[2]), euler[2], 0.0) + e[2]),
        select(np.isfinite(rates[0]), rates[0], 0.0) + e[3],
        select(np.isfinite(rates[1]), rates[1], 0.0) + e[4],
        select(np.isfinite(rates[2]), rates[2], 0.0) + e[5],
    )


@jitable
def _store_measurement(i, z, slot, meas, c):
    base = np.int64(c[_C.measurement_ring]) + 6 * slot
    for j in range(6):
        z[i, base + j] = meas[j]


@jitable
def _observed_measurement(i, z, kk, model, c):
    """The measurement the observation at step ``kk`` shows: the one taken ``sensing_delay`` substeps before
    ``kk``'s time (see :func:`env_step`), the initial measurement when that is before the episode start."""
    slots = np.int64(c[_C.measurement_slots])
    lag = np.int64(model[i, _M.sensing_delay]) // np.int64(c[_C.substeps])
    base = np.int64(c[_C.measurement_ring]) + 6 * ((kk - 1 - lag) % slots)
    return z[i, base], z[i, base + 1], z[i, base + 2], z[i, base + 3], z[i, base + 4], z[i, base + 5]


@jitable
def _write_obs(i, obs, meas, ref, ref_rate, prev, t, c):
    """Observation row ``i`` at time ``t`` [s] from the measurement ``meas`` (φ, θ, ψ, p, q, r)."""
    a0, a1, a2 = meas[0], meas[1], meas[2]
    lo, hi = _C.obs_low, _C.obs_high
    _put(obs, i, _B.angles, a0, lo, hi, c)
    _put(obs, i, _B.angles + 1, a1, lo, hi, c)
    _put(obs, i, _B.angles + 2, a2, lo, hi, c)
    _put(obs, i, _B.rates, meas[3], lo, hi, c)
    _put(obs, i, _B.rates + 1, meas[4], lo, hi, c)
    _put(obs, i, _B.rates + 2, meas[5], lo, hi, c)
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
def env_observe(i, x, z, prev, k, model, c, obs):
    """Observation of rows ``i`` after ``k[i]`` control steps (the one the last step or reset returned),
    written to ``obs[i]`` (float32)."""
    kk = k[i]
    t = kk * c[_C.dt]
    ref, ref_rate = reference_at(i, model, REFERENCE, t)
    meas = _observed_measurement(i, z, kk, model, c)
    _write_obs(i, obs, meas, ref, ref_rate, (prev[i, 0], prev[i, 1], prev[i, 2]), t, c)


@jitable
def start_episode(i, u, key, c, x, z, prev, k, model):
    """Start an episode in rows ``i``: the per-episode constants from the uniforms ``u[i]`` (layout
    :data:`DRAWS`) and the scenario's ranges in ``c`` into ``model[i]`` (whose reference part is already
    written), the initial state into ``x[i]``; step 0, previous action 0. The latency rings are filled by
    :func:`prime_episode` once the initial state is final; the models start their own parts."""
    mj, mi, mct, mcm = _M.inertia, _M.inv_inertia, _M.thrust_coef, _M.drag_coef
    ps = _C.parameter_spread
    for j in range(3):
        inertia = c[_C.nominal_inertia + j] * (1.0 + c[ps + j] * (2.0 * u[i, _D.plant + j] - 1.0))
        model[i, mj + j] = inertia
        model[i, mi + j] = 1.0 / inertia
    up, uf = _D.plant, _D.rotor_failure
    ct = c[_C.nominal_thrust_coef] * (1.0 + c[ps + 3] * (2.0 * u[i, up + 3] - 1.0))
    cm = c[_C.nominal_drag_coef] * (1.0 + c[ps + 4] * (2.0 * u[i, up + 4] - 1.0))
    model[i, _M.inv_motor_tau] = 1.0 / (c[_C.nominal_motor_tau] * (1.0 + c[ps + 5] * (2.0 * u[i, up + 5] - 1.0)))
    hit = u[i, uf] < c[_C.failure_probability]
    rotor = np.minimum(np.int64(u[i, uf + 1] * 4.0), 3)
    lo, hi = c[_C.failure_effectiveness], c[_C.failure_effectiveness + 1]
    eff = lo + (hi - lo) * u[i, uf + 2]
    for r in range(4):
        e = select(hit & (rotor == r), eff, 1.0)
        model[i, mct + r] = ct * e
        model[i, mcm + r] = cm * e
    for j in range(6):
        model[i, _M.sensor_bias + j] = c[_C.sensor_bias_scale + j] * (2.0 * u[i, _D.sensor_bias + j] - 1.0)
    la, ls = _C.actuation_latency, _C.sensing_latency
    model[i, _M.actuation_delay] = np.floor(c[la] + (c[la + 1] - c[la]) * u[i, _D.latency] + 0.5)
    model[i, _M.sensing_delay] = np.floor(c[ls] + (c[ls + 1] - c[ls]) * u[i, _D.latency + 1] + 0.5)

    ref, _ = reference_at(i, model, REFERENCE, 0.0)
    rand = c[_C.initial_random] != 0.0
    off, rr = c[_C.initial_angle_offset], c[_C.initial_rate_range]
    ia, ir, uo = _C.initial_angles, _C.initial_rates, _D.initial_offset
    roll = select(rand, ref[0] + off * (2.0 * u[i, uo] - 1.0), c[ia])
    pitch = select(rand, ref[1] + off * (2.0 * u[i, uo + 1] - 1.0), c[ia + 1])
    yaw = select(rand, ref[2] + off * (2.0 * u[i, uo + 2] - 1.0), c[ia + 2])
    q = _euler_to_quat(roll, pitch, yaw)
    x[i, 0], x[i, 1], x[i, 2], x[i, 3] = q[0], q[1], q[2], q[3]
    x[i, 4] = select(rand, rr * (2.0 * u[i, uo + 3] - 1.0), c[ir])
    x[i, 5] = select(rand, rr * (2.0 * u[i, uo + 4] - 1.0), c[ir + 1])
    x[i, 6] = select(rand, rr * (2.0 * u[i, uo + 5] - 1.0), c[ir + 2])
    for r in range(4):
        x[i, 7 + r] = c[_C.hover_rpm]
    for j in range(3):
        prev[i, j] = 0.0
    k[i] = 0


@jitable
def prime_episode(i, x, z, k, key, model, c):
    """Fill the latency rings of rows ``i`` at the start of an episode: every command slot with the reset
    command (the mixer's output for zero torque: hover), every measurement slot with the initial measurement
    (substep 0), which is what the observation shows until the first delayed measurement arrives."""
    w0 = c[_C.thrust]
    lo2, hi2 = c[_C.n2_min], c[_C.n2_max]
    ai = _C.allocation_inverse
    base = np.int64(c[_C.command_ring])
    for slot in range(np.int64(c[_C.command_slots])):
        for r in range(4):
            a = ai + 4 * r
            z[i, base + 4 * slot + r] = _mix_rotor(w0, 0.0, 0.0, 0.0, c[a], c[a + 1], c[a + 2], c[a + 3], lo2, hi2)
    euler = _quat_to_euler(x[i, 0], x[i, 1], x[i, 2], x[i, 3])
    meas = _measure(i, key, 0 * k[i], euler, (x[i, 4], x[i, 5], x[i, 6]), model, c)
    for slot in range(np.int64(c[_C.measurement_slots])):
        _store_measurement(i, z, slot, meas, c)


@jitable
def begin_episode(i, u, key, c, x, z, prev, k, model, obs):
    """:func:`start_episode`, :func:`prime_episode` and :func:`env_observe` of rows ``i`` in one pass (a reset
    without initial-state overrides): the first observation into ``obs[i]``."""
    start_episode(i, u, key, c, x, z, prev, k, model)
    prime_episode(i, x, z, k, key, model, c)
    env_observe(i, x, z, prev, k, model, c, obs)


@jitable
def env_step(i, x, z, prev, act, k, key, model, c, out, obs, td):
    """One control step of rows ``i`` under the disturbance torque ``td`` (τx, τy, τz) [N·m] of the
    registered models (:func:`quad_attitude_env.models.drivers` computes it and calls this), as five stages:
    :func:`actuate` (clip, mix, actuation ring), :func:`integrate` (RK4 substeps on the delayed commands),
    :func:`score` (errors, termination, reward terms, on the true state), :func:`measure` (this step's
    measurement into the sensing ring) and :func:`emit` (state write-back, outputs, observation). Updates
    ``x[i]``, ``z[i]`` (filter state), ``prev[i]`` (the clipped action) and ``k[i]`` in place, writes the
    step's outputs to ``out[i]`` (layout :data:`OUT`) and the observation at ``k + 1`` to ``obs[i]``.
    ``act`` is the raw (finite) normalized action, clipped here to [−1, 1].

    Latency, at the resolution of the physics substep h (S substeps per control step, delays in substeps):

    - actuation ``d_a``: the mixer's command of step ``k`` enters the command ring; RK4 substep ``j`` (time
      ``(kS + j)·h``) integrates with the command issued at step ``⌊(kS + j − d_a)/S⌋``, or the reset command
      (hover, zero torque) before the first command arrives. The rotor lag acts on that delayed command.
    - sensing ``d_s = aS + b`` (0 ≤ b < S): the measurement (truth + bias + noise of that substep) is taken
      once per step, after substep ``S − b``, into the measurement ring; the observation at step ``k`` shows
      the one taken at substep ``kS − d_s``, i.e. ``a`` ring slots back, or the initial measurement when that
      time is before the episode start.

    Zero latency is the same code with ``d_a = d_s = 0``: commands act at once, the measurement is taken at
    the end of the step.
    """
    kk = k[i]
    a, tc = actuate(i, z, act, kk, c)
    pl, geo = _plant(i, model), _geometry(c)
    s, cmd, meas, take = integrate(i, x, z, kk, key, td, pl, geo, model, c)
    t = (kk + 1) * c[_C.dt]
    ref, ref_rate = reference_at(i, model, REFERENCE, t)
    s, euler, err, flags, rewards = score(s, a, (prev[i, 0], prev[i, 1], prev[i, 2]), t, ref, ref_rate, c)
    measure(i, z, kk, key, s, euler, meas, take, model, c)
    emit(i, x, z, prev, k, out, obs, model, c, s, euler, ref, ref_rate, err, a, tc, cmd, td, flags, rewards, pl, geo)


@jitable
def actuate(i, z, act, kk, c):
    """Actuation stage of step ``kk``: the action clipped to [−1, 1], the commanded torque [N·m], the mixer's
    rotor commands (nominal allocation, per-rotor saturation) [rpm] into the command ring of ``z[i]``.
    Returns ``(clipped action, commanded torque)``."""
    a0, a1, a2 = clamp(act[i, 0], -1.0, 1.0), clamp(act[i, 1], -1.0, 1.0), clamp(act[i, 2], -1.0, 1.0)
    ts = _C.torque_scale
    tc0, tc1, tc2 = a0 * c[ts], a1 * c[ts + 1], a2 * c[ts + 2]
    w0 = c[_C.thrust]
    lo2, hi2 = c[_C.n2_min], c[_C.n2_max]
    ai = _C.allocation_inverse
    n1 = _mix_rotor(w0, tc0, tc1, tc2, c[ai], c[ai + 1], c[ai + 2], c[ai + 3], lo2, hi2)
    n2 = _mix_rotor(w0, tc0, tc1, tc2, c[ai + 4], c[ai + 5], c[ai + 6], c[ai + 7], lo2, hi2)
    n3 = _mix_rotor(w0, tc0, tc1, tc2, c[ai + 8], c[ai + 9], c[ai + 10], c[ai + 11], lo2, hi2)
    n4 = _mix_rotor(w0, tc0, tc1, tc2, c[ai + 12], c[ai + 13], c[ai + 14], c[ai + 15], lo2, hi2)
    here = np.int64(c[_C.command_ring]) + 4 * (kk % np.int64(c[_C.command_slots]))
    z[i, here], z[i, here + 1], z[i, here + 2], z[i, here + 3] = n1, n2, n3, n4
    return (a0, a1, a2), (tc0, tc1, tc2)


@jitable
def _plant(i, model):
    """Env ``i``'s true plant: Jx, Jy, Jz [kg·m²], their inverses, 1/τ_m [1/s], c_T (4) [N/rpm²], c_M (4)."""
    mj, mi, mct, mcm = _M.inertia, _M.inv_inertia, _M.thrust_coef, _M.drag_coef
    return (
        model[i, mj], model[i, mj + 1], model[i, mj + 2],
        model[i, mi], model[i, mi + 1], model[i, mi + 2], model[i, _M.inv_motor_tau],
        model[i, mct], model[i, mct + 1], model[i, mct + 2], model[i, mct + 3],
        model[i, mcm], model[i, mcm + 1], model[i, mcm + 2], model[i, mcm + 3],
    )  # fmt: skip


@jitable
def _geometry(c):
    """Rotor x (4) [m], rotor y (4) [m], spin sign (4)."""
    g = _C.rotor_geometry
    return (
        c[g], c[g + 1], c[g + 2], c[g + 3], c[g + 4], c[g + 5],
        c[g + 6], c[g + 7], c[g + 8], c[g + 9], c[g + 10], c[g + 11],
    )  # fmt: skip


@jitable
def integrate(i, x, z, kk, key, td, pl, geo, model, c):
    """Integration stage of step ``kk``: the RK4 substeps from ``x[i]`` under the disturbance torque ``td``
    [N·m] (held over the step), substep ``j`` on the command of step ``⌊(kS + j − d_a)/S⌋`` read from the
    command ring (see :func:`env_step`). Returns ``(state, the last substep's rotor commands [rpm], the
    measurement taken mid-step (zeros unless it is), the substep after which this step's measurement is
    taken (1..S))``."""
    s = (x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], x[i, 6], x[i, 7], x[i, 8], x[i, 9], x[i, 10])
    h = c[_C.physics_dt]
    nsub = np.int64(c[_C.substeps])
    d_act = np.int64(model[i, _M.actuation_delay])
    take = nsub - np.int64(model[i, _M.sensing_delay]) % nsub
    meas = (0.0 * h, 0.0 * h, 0.0 * h, 0.0 * h, 0.0 * h, 0.0 * h)
    # substep j integrates the command of step k − ⌊d_a/S⌋ − 1 while j < d_a mod S, then step k − ⌊d_a/S⌋
    ring, slots = np.int64(c[_C.command_ring]), np.int64(c[_C.command_slots])
    late = d_act % nsub
    new = ring + 4 * ((kk - d_act // nsub) % slots)
    old = ring + 4 * ((kk - d_act // nsub - 1) % slots)
    o1, o2, o3, o4 = z[i, old], z[i, old + 1], z[i, old + 2], z[i, old + 3]
    q1, q2, q3, q4 = z[i, new], z[i, new + 1], z[i, new + 2], z[i, new + 3]
    c1, c2, c3, c4 = q1, q2, q3, q4
    for j in range(nsub):
        early = j < late
        c1, c2, c3, c4 = select(early, o1, q1), select(early, o2, q2), select(early, o3, q3), select(early, o4, q4)
        s = _rk4_substep(s, (c1, c2, c3, c4, td[0], td[1], td[2]), pl, geo, h)
        now = (j + 1 == take) & (take < nsub)
        if any_(now):
            e = _quat_to_euler(s[0], s[1], s[2], s[3])
            meas = _keep(now, _measure(i, key, kk * nsub + j + 1, e, (s[4], s[5], s[6]), model, c), meas)
    return s, (c1, c2, c3, c4), meas, take


@jitable
def _keep(cond, a, b):
    """The 6-vector ``a`` where ``cond`` else ``b``."""
    return (
        select(cond, a[0], b[0]), select(cond, a[1], b[1]), select(cond, a[2], b[2]),
        select(cond, a[3], b[3]), select(cond, a[4], b[4]), select(cond, a[5], b[5]),
    )  # fmt: skip


@jitable
def score(s, a, p, t, ref, ref_rate, c):
    """Task stage at time ``t`` [s], on the true state ``s``: tracking errors, termination and the reward
    terms. Returns ``(state, Euler angles [rad], angle errors [rad], (finite, tilted, spinning, terminated),
    reward terms in the order of :data:`REWARD_TERMS`)``; a non-finite state (a guard: the rate limit ends a
    runaway long before) reads as zero errors, and state and angles are made finite (identity attitude, zero
    rates and rotor speeds) for the observation: the episode is over anyway."""
    roll, pitch, yaw = _quat_to_euler(s[0], s[1], s[2], s[3])
    e0, e1, e2 = wrap(ref[0] - roll), wrap(ref[1] - pitch), wrap(ref[2] - yaw)
    b0, b1, b2 = _euler_rates_to_body(roll, pitch, ref_rate[0], ref_rate[1], ref_rate[2])
    re0, re1, re2 = b0 - s[4], b1 - s[5], b2 - s[6]
    finite = np.isfinite(s[0])
    for j in range(1, 11):
        finite = finite & np.isfinite(s[j])
    tilt = c[_C.max_tilt]
    tilted = (np.abs(roll) > tilt) | (np.abs(pitch) > tilt)
    spinning = s[4] * s[4] + s[5] * s[5] + s[6] * s[6] > c[_C.max_rate] * c[_C.max_rate]
    terminated = np.logical_not(finite) | tilted | spinning
    e0, e1, e2 = select(finite, e0, 0.0), select(finite, e1, 0.0), select(finite, e2, 0.0)
    re0, re1, re2 = select(finite, re0, 0.0), select(finite, re1, 0.0), select(finite, re2, 0.0)
    rewards = _reward_terms((e0, e1, e2), (re0, re1, re2), a, p, terminated, t, c)
    s = (
        select(finite, s[0], 1.0), select(finite, s[1], 0.0), select(finite, s[2], 0.0),
        select(finite, s[3], 0.0), select(finite, s[4], 0.0), select(finite, s[5], 0.0),
        select(finite, s[6], 0.0), select(finite, s[7], 0.0), select(finite, s[8], 0.0),
        select(finite, s[9], 0.0), select(finite, s[10], 0.0),
    )  # fmt: skip
    euler = (select(finite, roll, 0.0), select(finite, pitch, 0.0), select(finite, yaw, 0.0))
    return s, euler, (e0, e1, e2), (finite, tilted, spinning, terminated), rewards


def _no_terms(e, re, a, p, terminated, t, c):
    return ()


def _with_term(before: Callable, term: Callable, at: int) -> Callable:
    """``before``'s terms and then ``term`` weighted by ``c[at]`` (a closure over both: numba compiles the
    captured functions as direct calls)."""

    @jitable
    def reward_terms(e, re, a, p, terminated, t, c):
        return before(e, re, a, p, terminated, t, c) + (term(c[at], e, re, a, p, terminated, t),)

    return reward_terms


def _table_sum(table) -> Callable:
    """``reward_terms(e, re, a, p, terminated, t, c)``: the tuple of every term of ``table`` (:data:`REWARDS`)
    with its weight from ``c``, in the table's order: a chain of closures, one per row (numba compiles calls,
    not loops over functions; no source is written)."""
    terms, w = jitable(_no_terms), CONST.at.reward_weights
    for j, (_, fn, _) in enumerate(table):
        terms = _with_term(terms, fn, w + j)
    return terms


_reward_terms = _table_sum(REWARDS)


@jitable
def measure(i, z, kk, key, s, euler, meas, take, model, c):
    """Sensing stage of step ``kk``: this step's measurement (the one taken mid-step by :func:`integrate`, or
    now, after the last substep, when ``take == S``) into the measurement ring of ``z[i]``."""
    nsub = np.int64(c[_C.substeps])
    end = take == nsub
    if any_(end):
        meas = _keep(end, _measure(i, key, kk * nsub + nsub, euler, (s[4], s[5], s[6]), model, c), meas)
    _store_measurement(i, z, kk % np.int64(c[_C.measurement_slots]), meas, c)


@jitable
def emit(i, x, z, prev, k, out, obs, model, c, s, euler, ref, ref_rate, err, a, tc, cmd, td, flags, rewards, pl, geo):
    """Output stage: the state, previous action and step count written back, the step's outputs into
    ``out[i]`` (layout :data:`OUT`) and the observation at the new step into ``obs[i]``."""
    for j in range(11):
        x[i, j] = s[j]
    prev[i, 0], prev[i, 1], prev[i, 2] = a[0], a[1], a[2]
    k1 = k[i] + 1
    k[i] = k1
    t = k1 * c[_C.dt]
    _, tq0, tq1, tq2 = _wrench(s[7], s[8], s[9], s[10], (pl[7], pl[8], pl[9], pl[10]), (pl[11], pl[12], pl[13], pl[14]),
                               geo)  # fmt: skip
    _put3(out, i, _O.euler, euler[0], euler[1], euler[2])
    _put3(out, i, _O.rates, s[4], s[5], s[6])
    _put3(out, i, _O.quaternion, s[0], s[1], s[2])
    out[i, _O.quaternion + 3] = s[3]
    _put3(out, i, _O.reference, ref[0], ref[1], ref[2])
    _put3(out, i, _O.reference_rates, ref_rate[0], ref_rate[1], ref_rate[2])
    _put3(out, i, _O.angle_error, err[0], err[1], err[2])
    _put3(out, i, _O.torque, tq0, tq1, tq2)
    _put3(out, i, _O.torque_cmd, tc[0], tc[1], tc[2])
    _put3(out, i, _O.rotor_rpm, s[7], s[8], s[9])
    out[i, _O.rotor_rpm + 3] = s[10]
    _put3(out, i, _O.rotor_rpm_cmd, cmd[0], cmd[1], cmd[2])
    out[i, _O.rotor_rpm_cmd + 3] = cmd[3]
    _put3(out, i, _O.disturbance_torque, td[0], td[1], td[2])
    out[i, _O.time] = t
    finite, tilted, spinning, terminated = flags
    out[i, _O.nonfinite] = select(finite, 0.0, 1.0)
    out[i, _O.tilted] = select(tilted, 1.0, 0.0)
    out[i, _O.spinning] = select(spinning, 1.0, 0.0)
    reward = rewards[0]
    for j in range(len(REWARD_TERMS)):
        out[i, _O.reward_alive + j] = rewards[j]
    for j in range(1, len(REWARD_TERMS)):
        reward = reward + rewards[j]  # always the sum of its terms
    out[i, _O.reward] = reward
    out[i, _O.terminated] = select(terminated, 1.0, 0.0)
    _write_obs(i, obs, _observed_measurement(i, z, k1, model, c), ref, ref_rate, a, t, c)


@jitable
def _put3(out, i, j, v0, v1, v2):
    out[i, j] = v0
    out[i, j + 1] = v1
    out[i, j + 2] = v2


# ---- drivers ---------------------------------------------------------------------------------------------
SCALAR_ROWS = 4
"""numpy backend: up to this many rows are stepped one at a time with a scalar index (numpy scalars are ~6×
faster than 1-element arrays; same operations, bit-identical results), more as one vectorized call."""


def numpy_driver(fn):
    """The numpy driver of the row function ``fn(i, *args)``: scalar rows for a few, one vectorized call for
    more. Overflow and invalid values are silenced: the noise hash wraps around uint64 on purpose, and a
    diverging state is detected and reported by the kernel."""

    def driver(rows, *args):
        with np.errstate(over="ignore", invalid="ignore"):
            if rows.shape[0] <= SCALAR_ROWS:
                for i in rows.tolist():
                    fn(i, *args)
            else:
                fn(rows, *args)

    return driver


def finite_guard(step):
    """The numpy step driver ``step`` returning False, touching nothing, if an action of ``rows`` is not
    finite (True after stepping)."""

    def guarded(rows, x, z, prev, act, k, key, model, c, out, obs):
        if not np.all(np.isfinite(act[rows])):
            return False
        step(rows, x, z, prev, act, k, key, model, c, out, obs)
        return True

    return guarded


def _observe_rows_loop(rows, x, z, prev, k, model, c, obs):
    for j in range(rows.shape[0]):
        env_observe(rows[j], x, z, prev, k, model, c, obs)


def _prime_rows_loop(rows, x, z, k, key, model, c):
    for j in range(rows.shape[0]):
        prime_episode(rows[j], x, z, k, key, model, c)


_LOOPS: dict[str, Callable] = {}


def numba_loop(name: str) -> Callable:
    """The compiled numba driver of ``observe`` or ``prime`` (which no model changes), compiled once."""
    if name not in _LOOPS:
        _LOOPS[name] = njit({"observe": _observe_rows_loop, "prime": _prime_rows_loop}[name])
    return _LOOPS[name]


class Drivers(NamedTuple):
    """The row drivers of one backend for one set of models (:func:`quad_attitude_env.models.drivers`); each
    takes ``rows`` (int64) first and works in place.

    - ``step(rows, x, z, prev, act, k, key, model, c, out, obs) -> bool``: the models' torque and
      :func:`env_step`; returns False, touching nothing, if an action of those rows is not finite;
    - ``observe(rows, x, z, prev, k, model, c, obs)``: :func:`env_observe`;
    - ``start(rows, u, key, c, x, z, prev, k, model)``: :func:`start_episode` and the models' starts (``u``
      (N, UNIFORMS) indexed by env row like the other arrays; only the rows started are read);
    - ``prime(rows, x, z, k, key, model, c)``: :func:`prime_episode`;
    - ``begin(rows, u, key, c, x, z, prev, k, model, obs)``: start, prime and observe in one call;
    - ``step_threads``, ``begin_threads``: ``step`` and ``begin`` with the rows spread over the threads of
      :func:`~quad_attitude_env.jit.set_threads` (numba's ``prange``; the numpy backend's are ``step`` and
      ``begin``). Every row is computed by the same code whichever thread runs it and rows share nothing, so
      the results are bit-identical whatever the thread count.
    """

    step: Callable
    observe: Callable
    start: Callable
    prime: Callable
    begin: Callable
    step_threads: Callable
    begin_threads: Callable
