"""Residual RL (Silver et al. 2018): PPO learns a bounded correction on top of a classical controller.

Applied action ``a = clip(base(obs) + β · residual, −1, 1)``. The base controller (PPN-PI by default, or the
cascade PID) runs inside :class:`ResidualWrapper` with its own per-env memory, reset with the env; the agent
observes the env observation plus, optionally, the base action (the Box is extended by 3 dims in [−1, 1]).

:class:`ZeroInitMlpPolicy` starts the policy's mean output at exactly zero (``action_net`` weights and bias = 0),
so an untrained residual agent with ``deterministic=True`` *is* the base controller; a small ``log_std_init``
keeps the exploration noise small. :class:`~agents.residual_policy.ResidualPolicy` combines base and agent behind
the controllers' ``predict``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnvWrapper

from .residual_policy import (  # noqa: F401 - re-exported: the inference side of residual RL
    BASE_PRESETS,
    BASES,
    ResidualPolicy,
    _augment,
    make_base,
    mix,
    residual_kwargs_from_meta,
    training_env_kwargs,
)
from .wrappers import vec_scenario


def _augmented_box(box: spaces.Box) -> spaces.Box:
    """The observation space with the base action (3 dims in [−1, 1]) appended."""
    ones = np.ones(3, np.float32)
    return spaces.Box(np.concatenate((box.low, -ones)), np.concatenate((box.high, ones)), dtype=np.float32)


class ResidualWrapper(gym.Wrapper):
    """Turn a classical controller into a residual-learning env (picklable: builds the base from ``env``).

    Parameters: ``base`` (``"ppn_pi"`` or ``"pid"``), ``base_params`` (preset name or dict of fields),
    ``beta`` (residual scale, in units of the normalized action), ``include_base_action`` (append the base
    action to the observation). ``info`` gains ``base_action``, ``residual`` and ``applied_action``.
    """

    def __init__(
        self,
        env: gym.Env,
        base: str = "ppn_pi",
        base_params: str | dict | None = "tuned",
        beta: float = 0.3,
        include_base_action: bool = True,
    ):
        super().__init__(env)
        if not (np.isfinite(beta) and beta > 0):
            raise ValueError(f"beta must be > 0, got {beta!r}")
        self.base_name, self.beta, self.include_base_action = base, float(beta), bool(include_base_action)
        self.base = make_base(env, base, base_params)
        self.base_params = self.base.params.to_dict()
        """The resolved base parameters (exactly what runs; recorded in the saved metadata)."""
        self.action_space = spaces.Box(-1.0, 1.0, shape=env.action_space.shape, dtype=np.float32)
        if self.include_base_action:
            self.observation_space = _augmented_box(env.observation_space)
        self._state = None
        self._base_action = np.zeros(3, dtype=np.float32)

    def _base_step(self, obs: np.ndarray, start: bool) -> np.ndarray:
        action, self._state = self.base.predict(
            obs, state=self._state, episode_start=np.array([start]), deterministic=True
        )
        self._base_action = np.asarray(action, dtype=np.float32).reshape(3)
        return _augment(obs, self._base_action) if self.include_base_action else obs

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._state = None
        out = self._base_step(obs, True)
        info["base_action"] = self._base_action.copy()
        return out, info

    def step(self, residual):
        residual = np.asarray(residual, dtype=np.float64).reshape(3)
        applied = mix(self._base_action, residual, self.beta)
        base_action = self._base_action.copy()
        obs, reward, terminated, truncated, info = self.env.step(applied.astype(np.float32))
        info["base_action"], info["residual"], info["applied_action"] = base_action, residual, applied
        return self._base_step(obs, False), reward, terminated, truncated, info


class ResidualVecWrapper(VecEnvWrapper):
    """:class:`ResidualWrapper` for a VecEnv (the ``native`` backend): one batched base controller for all envs.
    Rows that finished are reset through ``episode_start``; ``terminal_observation`` is augmented with the
    base action the base would have taken on it."""

    def __init__(
        self,
        venv,
        base: str = "ppn_pi",
        base_params: str | dict | None = "tuned",
        beta: float = 0.3,
        include_base_action: bool = True,
    ):
        import quad_attitude_env  # noqa: F401

        self.base_name, self.beta, self.include_base_action = base, float(beta), bool(include_base_action)
        probe = gym.make("QuadAttitude-v0", scenario=vec_scenario(venv))
        self.base = make_base(probe, base, base_params)
        probe.close()
        self.base_params = self.base.params.to_dict()
        obs_space = venv.observation_space
        if self.include_base_action:
            obs_space = _augmented_box(obs_space)
        super().__init__(
            venv, observation_space=obs_space, action_space=spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        )
        self._state = None
        self._base_action = np.zeros((venv.num_envs, 3), dtype=np.float32)

    def _base(self, obs, start):
        a, self._state = self.base.predict(obs, state=self._state, episode_start=start, deterministic=True)
        self._base_action = np.asarray(a, dtype=np.float32)
        return _augment(obs, self._base_action) if self.include_base_action else obs

    def reset(self):
        obs = self.venv.reset()
        self._state = None
        return self._base(obs, np.ones(self.num_envs, dtype=bool))

    def step_async(self, actions):
        self.venv.step_async(mix(self._base_action, actions, self.beta).astype(np.float32))

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        prev_state = None if self._state is None else np.array(self._state, copy=True)
        if self.include_base_action and dones.any():
            for i in np.flatnonzero(dones):
                term = infos[i].get("terminal_observation")
                if term is not None:
                    row = None if prev_state is None else prev_state[i : i + 1]
                    a, _ = self.base.predict(term[None], state=row, episode_start=np.array([False]))
                    infos[i]["terminal_observation"] = _augment(term, np.asarray(a).reshape(3))
        return self._base(obs, np.asarray(dones, dtype=bool)), rew, dones, infos


ResidualWrapper.vec_wrapper = ResidualVecWrapper


class ZeroInitMlpPolicy(ActorCriticPolicy):
    """``MlpPolicy`` whose action mean starts at exactly zero (``action_net`` weights and bias zeroed)."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        import torch as th

        with th.no_grad():
            self.action_net.weight.zero_()
            self.action_net.bias.zero_()
