"""The Jacobians of a learned policy by the chain rule through its numpy inference path (no torch).

For :class:`~agents.policy.LearnedAgent` (``jacobians``, the :class:`controllers.linear.Linearizable` protocol):
history features (:func:`~agents.features.history_features`) → privileged padding (zeros) → ``VecNormalize``
(``(x − μ)/σ``, zero slope where clipped) → the MLP's affine layers and ``tanh``/``ReLU`` activations → the
SAC/TQC squash → the clip to the action bounds → ``ScaledAction`` (or the clip to [−1, 1]). Each stage is a
Jacobian of its own inputs; the product is the policy's :class:`~controllers.linear.Jacobians`. The residual
policy's (:mod:`agents.residual_policy`) chains its base's Jacobians (the classical law, linearized as a black
box) through the agent's input (observation and base action) and the mix ``clip(base + β·clip(r))``.

Each function takes one row (float64) and returns ``(value, jacobians)``; memory orders are the policy's state
columns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quad_attitude_env.task import OBS_DIM, OBS_SLICES

from .features import FINE_RATE_RATIO

_RATES, _PREV, _ERR, _REF_RATES = (OBS_SLICES[k] for k in ("rates", "prev_action", "angle_error", "ref_rates"))


def _eye_cols(n_rows: int, n_cols: int, cols: slice, scale: float = 1.0) -> np.ndarray:
    """(n_rows, n_cols) with ``scale`` on row i, column ``cols.start + i``."""
    out = np.zeros((n_rows, n_cols))
    out[np.arange(n_rows), np.arange(cols.start, cols.start + n_rows)] = scale
    return out


def history_jacobians(
    obs: np.ndarray, memory: np.ndarray, agent: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Features ``x`` and new memory ``m⁺`` of one running row (not a fresh start) of
    :func:`~agents.features.history_features` with ``agent``'s spec, and their Jacobians:
    ``(x, ∂x/∂o, ∂x/∂m, m⁺, ∂m⁺/∂o, ∂m⁺/∂m)``; ``obs`` has the raw width ``d`` (its first 19 columns are the env's)."""
    d, width = obs.size, memory.size
    alpha, lam, fine, k = agent.history_alpha, agent.integral_lambda, agent.fine_scale, agent.action_history
    rates, prev, err = obs[_RATES], obs[_PREV], obs[_ERR]
    mz = slice(6, 9) if lam is not None else None
    mp = slice(width - 3 * k, width) if k else None
    feats: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = [(obs.copy(), np.eye(d), np.zeros((d, width)))]
    mem: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    # Δ rates and the memory of the rates
    d_o, d_m = _eye_cols(3, d, _RATES), -_eye_cols(3, width, slice(0, 3))
    if agent.delta_rates:
        feats.append((rates - memory[:3], d_o, d_m))
    mem.append((rates.copy(), _eye_cols(3, d, _RATES), np.zeros((3, width))))
    # lagged applied action
    lpf = memory[3:6] + alpha * (prev - memory[3:6])
    lpf_o, lpf_m = _eye_cols(3, d, _PREV, alpha), _eye_cols(3, width, slice(3, 6), 1.0 - alpha)
    feats.append((lpf, lpf_o, lpf_m))
    mem.append((lpf, lpf_o, lpf_m))
    z = z_o = z_m = None
    if lam is not None:
        z = lam * memory[mz] + (1.0 - lam) * err
        z_o, z_m = _eye_cols(3, d, _ERR, 1.0 - lam), _eye_cols(3, width, mz, lam)
        feats.append((z, z_o, z_m))
        mem.append((z, z_o, z_m))
    if fine is not None:
        inner = [(err / fine, _eye_cols(3, d, _ERR, 1.0 / fine), np.zeros((3, width)))]
        scale = 1.0 / (FINE_RATE_RATIO * fine)
        inner.append(((obs[_REF_RATES] - rates) * scale, _eye_cols(3, d, _REF_RATES, scale)
                      - _eye_cols(3, d, _RATES, scale), np.zeros((3, width))))  # fmt: skip
        if lam is not None:
            inner.append((z / fine, z_o / fine, z_m / fine))
        u = np.concatenate([v for v, _, _ in inner])
        slope = 1.0 - np.tanh(u) ** 2
        feats.append((np.tanh(u), slope[:, None] * np.vstack([o for _, o, _ in inner]),
                      slope[:, None] * np.vstack([m for _, _, m in inner])))  # fmt: skip
    if k:
        past = memory[mp]
        feats.append((past.copy(), np.zeros((3 * k, d)), _eye_cols(3 * k, width, mp)))
        shifted_m = np.zeros((3 * k, width))
        shifted_m[3:, mp.start : mp.start + 3 * (k - 1)] = np.eye(3 * (k - 1))
        shifted_o = np.zeros((3 * k, d))
        shifted_o[:3] = _eye_cols(3, d, _PREV)
        mem.append((np.concatenate([prev, past[: 3 * (k - 1)]]), shifted_o, shifted_m))
    x, x_o, x_m = (np.concatenate([f[i] for f in feats]) for i in range(3))
    m_new, mn_o, mn_m = (np.concatenate([f[i] for f in mem]) for i in range(3))
    return x, x_o, x_m, m_new, mn_o, mn_m


def mlp_jacobian(mean_action: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(action, ∂action/∂x)`` of :class:`~agents.inference.MlpMeanAction` at one normalized input ``x``:
    affine layers, activations, the squash and the clip to the action bounds (zero rows where clipped)."""
    h = np.asarray(x, dtype=np.float32).astype(np.float64)  # the network sees float32 inputs
    jac = np.eye(h.size)
    for wt, b, activation in mean_action._layers:
        h = b + h @ wt
        jac = wt.T @ jac
        if activation == "Tanh":
            h = np.tanh(h)
            jac = (1.0 - h**2)[:, None] * jac
        elif activation == "ReLU":
            jac = (h > 0)[:, None] * jac
            h = np.maximum(h, 0.0)
    low, high = mean_action.low, mean_action.high
    if mean_action.squash:
        t = np.tanh(h)
        jac = (0.5 * (1.0 - t**2) * (high - low))[:, None] * jac
        h = low + 0.5 * (t + 1.0) * (high - low)
    inside = (h > low) & (h < high)
    return np.clip(h, low, high), inside[:, None] * jac


def agent_jacobians(agent: Any, obs: np.ndarray, memory: np.ndarray | None):
    """``(action, ∂a/∂o, ∂a/∂m, m⁺, ∂m⁺/∂o, ∂m⁺/∂m)`` of a :class:`~agents.policy.LearnedAgent` at one raw
    observation row ``obs`` (any width the agent takes) and memory row (None for a memoryless agent)."""
    obs = np.asarray(obs, dtype=np.float32).astype(np.float64)  # predict rounds the observation to float32
    d = obs.size
    if agent.history_alpha is not None:
        x, x_o, x_m, m_new, mn_o, mn_m = history_jacobians(obs, np.asarray(memory, dtype=float), agent)
    else:
        x, x_o, x_m = obs, np.eye(d), np.zeros((d, 0))
        m_new, mn_o, mn_m = np.zeros(0), np.zeros((0, d)), np.zeros((0, 0))
    if agent.privileged_dims:
        pad = agent.privileged_dims
        x = np.concatenate([x, np.zeros(pad)])
        x_o, x_m = np.vstack([x_o, np.zeros((pad, d))]), np.vstack([x_m, np.zeros((pad, x_m.shape[1]))])
    x = x.astype(np.float32).astype(np.float64)  # the features are float32
    if agent.obs_mean is not None:
        scaled = (x - agent.obs_mean) / agent.obs_std
        slope = (np.abs(scaled) < agent.clip_obs) / agent.obs_std
        x = np.clip(scaled, -agent.clip_obs, agent.clip_obs)
        x_o, x_m = slope[:, None] * x_o, slope[:, None] * x_m
    action, net = mlp_jacobian(agent.mean_action, x)
    if agent.action_scale is not None:
        u = np.clip(action, -1.0, 1.0)
        inner = (action > -1.0) & (action < 1.0)
        scaled = agent.action_scale * u
        outer = (scaled > -1.0) & (scaled < 1.0)
        action, gain = np.clip(scaled, -1.0, 1.0), agent.action_scale * inner * outer
    else:
        gain = ((action > -1.0) & (action < 1.0)).astype(float)
        action = np.clip(action, -1.0, 1.0)
    a_x = gain[:, None] * net
    return action, a_x @ x_o, a_x @ x_m, m_new, mn_o, mn_m


def learned_jacobians(agent: Any, observation: np.ndarray, state: Any):
    """:class:`controllers.linear.Jacobians` of a :class:`~agents.policy.LearnedAgent` at one env observation
    (19,) and its ``predict`` state (a (1, width) memory, or None)."""
    from controllers.linear import Jacobians

    memory = None if state is None else np.asarray(state, dtype=float).reshape(-1)
    if agent.history_alpha is not None and memory is None:
        raise ValueError("a learned agent with history features is linearized at a running state, not None")
    _, a_o, a_m, _, m_o, m_m = agent_jacobians(agent, observation, memory)
    return Jacobians(m_m, m_o, a_m, a_o)


def residual_jacobians(policy: Any, observation: np.ndarray, state: Any):
    """:class:`controllers.linear.Jacobians` of a :class:`~agents.residual_policy.ResidualPolicy`: memory
    ``[base state, agent memory]`` (its :meth:`~agents.residual_policy.ResidualPolicy.state_vector` order)."""
    from controllers.linear import Jacobians, policy_jacobians

    obs = np.asarray(observation, dtype=float).reshape(OBS_DIM)
    base_state, agent_state = policy.split_state(state)
    base = policy_jacobians(policy.base, obs, base_state)
    base_action, _ = policy.base.predict(obs[None, :].astype(np.float32), state=base_state,
                                         episode_start=np.zeros(1, bool), deterministic=True)  # fmt: skip
    base_action = np.asarray(base_action, dtype=float).reshape(3)
    sb = base.state_size
    if policy.include_base_action:
        x = np.concatenate([obs, base_action])
        x_o, x_mb = np.vstack([np.eye(OBS_DIM), base.d]), np.vstack([np.zeros((OBS_DIM, sb)), base.c])
    else:
        x, x_o, x_mb = obs, np.eye(OBS_DIM), np.zeros((OBS_DIM, sb))
    memory = None if agent_state is None else np.asarray(agent_state, dtype=float).reshape(-1)
    res, r_x, r_mr, _, mr_x, mr_mr = agent_jacobians(policy.agent, x, memory)
    inner = (res > -1.0) & (res < 1.0)
    total = base_action + policy.beta * np.clip(res, -1.0, 1.0)
    outer = ((total > -1.0) & (total < 1.0)).astype(float)
    g = policy.beta * inner
    c = outer[:, None] * np.hstack([base.c + g[:, None] * (r_x @ x_mb), g[:, None] * r_mr])
    d = outer[:, None] * (base.d + g[:, None] * (r_x @ x_o))
    sr = mr_mr.shape[0]
    a = np.block([[base.a, np.zeros((sb, sr))], [mr_x @ x_mb, mr_mr]])
    b = np.vstack([base.b, mr_x @ x_o])
    return Jacobians(a, b, c, d)
