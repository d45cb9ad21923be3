"""Env wrappers used in training (listed in the hyperparameter file's ``env_wrapper``) and re-applied by
:func:`agents.load_agent` at ``predict`` time, so a loaded agent acts on the raw ``QuadAttitude-v0``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper


class ScaledAction(gym.ActionWrapper):
    """Agent action ``u ∈ [−1, 1]³`` → env action ``clip(scale · u, −1, 1)``.

    The env's ±1 is the full torque authority (≈ 250 rad/s² in roll); a tuned cascade PID on ``default`` uses
    |a| < 0.07 (99th percentile 0.026), so an unscaled Gaussian policy spends its exploration noise on
    violent torques. ``scale`` (per axis or scalar) shrinks the agent's authority to what the task needs.
    """

    def __init__(self, env: gym.Env, scale: float | list[float] = 0.2):
        super().__init__(env)
        self.scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
        if not np.all((self.scale > 0) & (self.scale <= 1)):
            raise ValueError(f"scale must be in (0, 1], got {scale!r}")
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)

    def action(self, action):
        return np.clip(self.scale * np.clip(np.asarray(action, dtype=np.float64), -1, 1), -1, 1).astype(np.float32)


class ScaledActionVec(VecEnvWrapper):
    """:class:`ScaledAction` for a VecEnv (the ``native`` backend)."""

    def __init__(self, venv, scale: float | list[float] = 0.2):
        super().__init__(venv)
        self.scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()

    def step_async(self, actions):
        self.venv.step_async(np.clip(self.scale * np.clip(actions, -1, 1), -1, 1).astype(np.float32))

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


ScaledAction.vec_wrapper = ScaledActionVec
