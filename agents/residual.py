"""Residual RL (Silver et al. 2018): PPO learns a bounded correction on top of a classical controller.

Applied action ``a = clip(base(obs) + β · residual, −1, 1)``. The base controller (PPN-PI by default, or the
cascade PID) runs inside :class:`ResidualWrapper` (a batched :class:`~agents.transform.Transform`) with its own
per-env memory, fresh with each episode; the agent observes the env observation plus, optionally, the base
action (the Box is extended by 3 dims in [−1, 1]).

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

from quad_attitude_env.scenarios import Scenario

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
from .transform import Memory, Transform


def _augmented_box(box: spaces.Box) -> spaces.Box:
    """The observation space with the base action (3 dims in [−1, 1]) appended."""
    ones = np.ones(3, np.float32)
    return spaces.Box(np.concatenate((box.low, -ones)), np.concatenate((box.high, ones)), dtype=np.float32)


class ResidualWrapper(Transform):
    """Turn a classical controller into a residual-learning env: one batched base controller for all envs, built
    from the scenario (dt, torque scale, nominal inertia); its state starts fresh with each episode.

    Parameters: ``base`` (``"ppn_pi"`` or ``"pid"``), ``base_params`` (preset name or dict of fields),
    ``beta`` (residual scale, in units of the normalized action), ``include_base_action`` (append the base
    action to the observation; a ``terminal_observation`` gets the base action the base would take on it).
    Memory: ``{"state": base state (n, k), "base_action": (n, 3)}`` (read it with :meth:`base_action`). The gym
    form's ``info`` gains ``base_action``, ``residual`` and ``applied_action``.
    """

    def __init__(
        self,
        scenario: Scenario,
        base: str = "ppn_pi",
        base_params: str | dict | None = "tuned",
        beta: float = 0.3,
        include_base_action: bool = True,
    ):
        import quad_attitude_env  # noqa: F401  (registers the id)

        super().__init__(scenario)
        if not (np.isfinite(beta) and beta > 0):
            raise ValueError(f"beta must be > 0, got {beta!r}")
        self.base_name, self.beta, self.include_base_action = base, float(beta), bool(include_base_action)
        probe = gym.make("QuadAttitude-v0", scenario=scenario)
        try:
            self.base = make_base(probe, base, base_params)
        finally:
            probe.close()
        self.base_params = self.base.params.to_dict()
        """The resolved base parameters (exactly what runs; recorded in the saved metadata)."""

    @staticmethod
    def base_action(memory: Memory) -> np.ndarray:
        """The base controller's action (n, 3) on the current observation: what the next residual is added to."""
        return memory["base_action"]

    def observation_space(self, space: spaces.Box) -> spaces.Box:
        return _augmented_box(space) if self.include_base_action else space

    def action_space(self, space: spaces.Box) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32)

    def _base(self, obs, state, episode_start) -> tuple[np.ndarray, Memory]:
        action, state = self.base.predict(obs, state=state, episode_start=episode_start, deterministic=True)
        action = np.asarray(action, dtype=np.float32)
        out = _augment(obs, action) if self.include_base_action else obs
        return out, {"state": state, "base_action": action}

    def action(self, action: np.ndarray, memory: Memory) -> np.ndarray:
        return mix(memory["base_action"], action, self.beta).astype(np.float32)

    def start(self, obs, env, rows):
        out, memory = self._base(obs, None, np.ones(len(obs), dtype=bool))
        return out, memory, {"base_action": memory["base_action"]}

    def step(self, obs, reward, memory, action, env):
        residual = np.asarray(action, dtype=np.float64)
        info = {"base_action": memory["base_action"], "residual": residual,
                "applied_action": mix(memory["base_action"], residual, self.beta)}  # fmt: skip
        out, memory = self._base(obs, memory["state"], None)
        return out, reward, memory, info


class ZeroInitMlpPolicy(ActorCriticPolicy):
    """``MlpPolicy`` whose action mean starts at exactly zero (``action_net`` weights and bias zeroed)."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        import torch as th

        with th.no_grad():
            self.action_net.weight.zero_()
            self.action_net.bias.zero_()
