"""The features and action scaling of the training wrappers as plain numpy functions (no SB3, no torch): what a
loaded agent re-applies in ``predict`` (:mod:`agents.wrappers` holds the env wrappers that use them)."""

from __future__ import annotations

import math

import numpy as np

from quad_attitude_env.task import OBS_SLICES


def scale_action(action, scale: np.ndarray) -> np.ndarray:
    """``clip(scale · clip(u, −1, 1), −1, 1)`` as float64: what :class:`ScaledAction` sends to the env."""
    return np.clip(scale * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0), -1.0, 1.0)


def lag_coefficient(dt: float, tau: float) -> float:
    """Per-step coefficient ``α = 1 − exp(−dt/τ)`` of a first-order lag with time constant ``tau`` [s] sampled
    every ``dt`` [s] (the rotor-lag model of the env's physics, at the control rate). ``math.exp``: the same
    bits on every CPU (numpy's vectorized exp differs in the last bit between instruction sets)."""
    if not tau > 0:
        raise ValueError(f"motor_tau must be > 0 s, got {tau!r}")
    return 1.0 - math.exp(-dt / tau)


# ---- history features ------------------------------------------------------------------------------------------
_RATES = OBS_SLICES["rates"]
_PREV = OBS_SLICES["prev_action"]
_ERR = OBS_SLICES["angle_error"]
_TIME = OBS_SLICES["time"].start
N_HISTORY = 6
"""Extra observation dims of :class:`HistoryFeatures`: Δ body rates over one step (3), low-passed applied action (3);
plus :data:`N_INTEGRAL` with ``integral_tau`` set."""
N_INTEGRAL = 3
"""Extra dims of :class:`HistoryFeatures` with ``integral_tau``: leaky integral of the angle error (3)."""
FINE_RATE_RATIO = 10.0
"""``fine_scale`` [rad] × this = the scale [rad/s] of the fine body-rate tracking error feature."""
_REF_RATES = OBS_SLICES["ref_rates"]


def n_fine(fine_scale: float | None, integral: bool) -> int:
    """Extra dims of :class:`HistoryFeatures` with ``fine_scale``: tanh(angle error / s), tanh(rate error /
    (10 s)) and, with the integral, tanh(z / s)."""
    return 0 if fine_scale is None else 6 + (3 if integral else 0)


def integral_lambda(dt: float, integral_tau: float | None) -> float | None:
    """Per-step decay ``λ = exp(−dt/τ)`` of the leaky error integrator (``math.exp``, as in
    :func:`lag_coefficient`), or None (no integral features)."""
    if integral_tau is None:
        return None
    if not integral_tau > 0:
        raise ValueError(f"integral_tau must be > 0 s, got {integral_tau!r}")
    return math.exp(-dt / float(integral_tau))


def history_features(
    obs: np.ndarray,
    memory: np.ndarray | None,
    episode_start: np.ndarray | None,
    alpha: float,
    lam: float | None = None,
    fine_scale: float | None = None,
    delta_rates: bool = True,
    action_history: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Append :data:`N_HISTORY` features to a batch ``obs`` (n, d ≥ 19) given per-row ``memory`` (n, 6):
    ``rates_t − rates_{t−1}`` [rad/s per step] (a measured angular acceleration) and the applied action passed
    through a first-order lag ``ā ← ā + α (a_prev − ā)`` (an estimate of the rotor torque the motors have reached).
    With ``lam`` (see :func:`integral_lambda`) also :data:`N_INTEGRAL` dims, memory (n, 9): the leaky integral
    of the measured wrapped angle error ``obs[angle_error]`` normalized by its time constant,
    ``z ← λ z + (1 − λ) e`` (= ``(1/τ)∫ e^{−(t−s)/τ} e(s) ds`` [rad]: the error's recent mean, same unit and scale
    as ``angle_error``; the integral action a memoryless policy lacks).
    With ``fine_scale`` ``s`` [rad] also :func:`n_fine` memoryless dims ``tanh(e/s)``, ``tanh((ref_rates −
    rates)/(10 s))`` (and ``tanh(z/s)``): the errors at fine resolution. ``VecNormalize``'s running statistics
    are set by the large errors of early training and initial transients (std of ``angle_error`` ≈ 0.1 rad), so
    the sub-degree errors the policy must resolve at the end arrive as inputs of ~0.05 without these.
    ``delta_rates=False`` leaves out the Δ-rate dims (with gyro noise they are mostly differentiated noise).
    ``action_history`` k > 0 appends the k applied actions before ``prev_action`` (``a_{t−2}, …, a_{t−1−k}``, 3k
    dims, memory 3k more): under a transport delay of d control steps the actions still in flight are what the
    measurement cannot show yet.
    Rows with ``episode_start`` True, observed time 0, or no memory start fresh (Δrate 0, ā = a_prev, z from 0)."""
    obs = np.asarray(obs, dtype=np.float32)
    n = obs.shape[0]
    width = (6 if lam is None else 9) + 3 * action_history
    rates = obs[:, _RATES].astype(np.float64)
    prev = obs[:, _PREV].astype(np.float64)
    fresh = obs[:, _TIME] <= 0.0
    if episode_start is not None:
        fresh = fresh | np.asarray(episode_start, dtype=bool).reshape(n)
    if memory is None or np.shape(memory) != (n, width):
        memory = np.zeros((n, width))
        fresh = np.ones(n, dtype=bool)
    last_rates = np.where(fresh[:, None], rates, memory[:, :3])
    lpf = np.where(fresh[:, None], prev, memory[:, 3:6] + alpha * (prev - memory[:, 3:6]))
    parts, mem = [obs, (rates - last_rates).astype(np.float32), lpf.astype(np.float32)], [rates, lpf]
    if not delta_rates:
        del parts[1]
    if lam is not None:
        err = obs[:, _ERR].astype(np.float64)
        z = np.where(fresh[:, None], 0.0, lam * memory[:, 6:9]) + (1.0 - lam) * err
        parts.append(z.astype(np.float32))
        mem.append(z)
    if fine_scale is not None:
        fine = [obs[:, _ERR] / fine_scale, (obs[:, _REF_RATES] - obs[:, _RATES]) / (FINE_RATE_RATIO * fine_scale)]
        if lam is not None:
            fine.append(z / fine_scale)
        parts.append(np.tanh(np.concatenate(fine, axis=1)).astype(np.float32))
    if action_history:
        past = np.where(fresh[:, None], np.tile(prev, action_history), memory[:, width - 3 * action_history :])
        parts.append(past.astype(np.float32))
        mem.append(np.concatenate([prev, past[:, : 3 * (action_history - 1)]], axis=1))
    return np.concatenate(parts, axis=1), np.concatenate(mem, axis=1)
