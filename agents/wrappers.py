"""Env wrappers used in training (listed in the hyperparameter file's ``env_wrapper``) and re-applied by
:func:`agents.load_agent` at ``predict`` time, so a loaded agent acts on the raw ``QuadAttitude-v0``."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from quad_attitude_env.scenarios import Scenario
from quad_attitude_env.task import RATE_BOUND

from .features import (  # noqa: F401 - re-exported: the wrappers' numpy functions
    FINE_RATE_RATIO,
    N_HISTORY,
    N_INTEGRAL,
    history_features,
    integral_lambda,
    lag_coefficient,
    n_fine,
    scale_action,
)


def vec_scenario(venv) -> Scenario:
    """The :class:`~quad_attitude_env.scenarios.Scenario` of a native VecEnv (below any VecEnv wrappers): the
    one source of dt, rotor lag and plant constants for the VecEnv forms of the wrappers."""
    inner = venv
    while not hasattr(inner, "get_attr") or not inner.has_attr("scenario"):
        inner = inner.venv
    return inner.get_attr("scenario", [0])[0]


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
        return scale_action(action, self.scale).astype(np.float32)


class ScaledActionVec(VecEnvWrapper):
    """:class:`ScaledAction` for a VecEnv (the ``native`` backend)."""

    def __init__(self, venv, scale: float | list[float] = 0.2):
        super().__init__(venv)
        self.scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()

    def step_async(self, actions):
        self.venv.step_async(scale_action(actions, self.scale).astype(np.float32))

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


ScaledAction.vec_wrapper = ScaledActionVec


def _check_fine(fine_scale: float | None) -> float | None:
    if fine_scale is not None and not fine_scale > 0:
        raise ValueError(f"fine_scale must be > 0 rad, got {fine_scale!r}")
    return None if fine_scale is None else float(fine_scale)


def _extended_box(
    box: spaces.Box, integral: bool = False, fine: int = 0, delta_rates: bool = True, actions: int = 0
) -> spaces.Box:
    extra = [np.full(3 if delta_rates else 0, 2 * RATE_BOUND, np.float32), np.ones(3, np.float32)]
    if integral:
        extra.append(np.full(3, np.pi, np.float32))
    extra.append(np.ones(fine + 3 * actions, np.float32))
    ext = np.concatenate(extra)
    high = np.concatenate((box.high, ext))
    low = np.concatenate((box.low, -ext))
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


@dataclass(frozen=True)
class HistorySpec:
    """What :func:`history_features` computes for one env: the lag coefficient ``alpha`` (rotor lag at the
    control step), the integrator decay ``lam`` (or None), ``fine_scale`` [rad] (or None), ``delta_rates``,
    ``action_history`` (past actions appended)."""

    alpha: float
    lam: float | None = None
    fine_scale: float | None = None
    delta_rates: bool = True
    action_history: int = 0

    @classmethod
    def of(
        cls, scenario: Scenario, integral_tau=None, fine_scale=None, delta_rates: bool = True, action_history: int = 0
    ) -> HistorySpec:
        """From a scenario: its control step dt and nominal rotor lag ``params.motor_tau``."""
        if int(action_history) != action_history or action_history < 0:
            raise ValueError(f"action_history must be an integer >= 0, got {action_history!r}")
        return cls(
            lag_coefficient(scenario.dt, scenario.params.motor_tau),
            integral_lambda(scenario.dt, integral_tau),
            _check_fine(fine_scale),
            bool(delta_rates),
            int(action_history),
        )

    def box(self, box: spaces.Box) -> spaces.Box:
        """The observation space with the features appended."""
        integral = self.lam is not None
        return _extended_box(box, integral, n_fine(self.fine_scale, integral), self.delta_rates, self.action_history)

    def __call__(self, obs, memory, episode_start) -> tuple[np.ndarray, np.ndarray]:
        """:func:`history_features` of a batch with this spec."""
        return history_features(
            obs, memory, episode_start, self.alpha, self.lam, self.fine_scale, self.delta_rates, self.action_history
        )


class HistoryFeatures(gym.Wrapper):
    """Give a memoryless policy the signals a cascade PID gets from its filters: the one-step change of the
    measured body rates (angular acceleration, the D term), a first-order lag of the applied actions with the
    nominal motor time constant (where the rotor torque is, which the observation's ``prev_action`` alone does
    not tell under motor lag; dt and the time constant are the wrapped env's: its control step and its scenario's
    nominal ``params.motor_tau``) and, with ``integral_tau`` [s], a leaky integral of the angle error (the I term:
    it sees the slowly varying disturbance torques and sensor-bias effects a memoryless policy cannot) and, with
    ``fine_scale`` [rad], the errors at fine resolution (``tanh(e/s)``, see :func:`history_features`).
    Appends :data:`N_HISTORY` (+ :data:`N_INTEGRAL`, + :func:`n_fine`) dims; :func:`agents.load_agent` re-applies it in
    ``predict`` with the memory carried in ``state``."""

    def __init__(
        self,
        env: gym.Env,
        integral_tau: float | None = None,
        fine_scale: float | None = None,
        delta_rates: bool = True,
        action_history: int = 0,
    ):
        super().__init__(env)
        self.history = HistorySpec.of(env.unwrapped.scenario, integral_tau, fine_scale, delta_rates, action_history)
        self.alpha, self.lam, self.integral_tau = self.history.alpha, self.history.lam, integral_tau
        self.observation_space = self.history.box(env.observation_space)
        self._mem = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        feat, self._mem = self.history(obs[None], None, np.array([True]))
        return feat[0], info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        feat, self._mem = self.history(obs[None], self._mem, None)
        return feat[0], reward, terminated, truncated, info


class HistoryFeaturesVec(VecEnvWrapper):
    """:class:`HistoryFeatures` for a VecEnv (the ``native`` backend); dt and the rotor lag from its scenario."""

    def __init__(
        self,
        venv,
        integral_tau: float | None = None,
        fine_scale: float | None = None,
        delta_rates: bool = True,
        action_history: int = 0,
    ):
        self.history = HistorySpec.of(vec_scenario(venv), integral_tau, fine_scale, delta_rates, action_history)
        self.alpha, self.lam, self.integral_tau = self.history.alpha, self.history.lam, integral_tau
        super().__init__(venv, observation_space=self.history.box(venv.observation_space))
        self._mem = None

    def reset(self):
        feat, self._mem = self.history(self.venv.reset(), None, None)
        return feat

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        old = self._mem
        ended = [i for i in np.flatnonzero(dones) if infos[i].get("terminal_observation") is not None]
        if ended and old is not None:
            terminal = np.stack([infos[i]["terminal_observation"] for i in ended])
            features = self.history(terminal, old[ended], None)[0]  # rows are independent: one batched call
            for i, f in zip(ended, features):
                infos[i]["terminal_observation"] = f
        feat, self._mem = self.history(obs, old, dones)
        return feat, rew, dones, infos


HistoryFeatures.vec_wrapper = HistoryFeaturesVec


def precision_bonus(angle_error: np.ndarray, sigma: float, weight: float) -> np.ndarray:
    """``weight · exp(−‖z1‖₁ / sigma)`` per row of ``angle_error`` (n, 3) [rad]; 0 where the error is not finite
    (a diverged state, which ends the episode)."""
    err = np.abs(np.asarray(angle_error, dtype=np.float64)).sum(axis=1)
    finite = np.isfinite(err)
    return np.where(finite, weight * np.exp(-np.where(finite, err, 0.0) / sigma), 0.0)


def _check_precision(sigma: float, weight: float, floor: float) -> tuple[float, float, float]:
    if not sigma > 0:
        raise ValueError(f"PrecisionReward sigma must be > 0, got {sigma!r}")
    if not weight >= 0:
        raise ValueError(f"PrecisionReward weight must be >= 0, got {weight!r}")
    if not (np.isfinite(floor) and floor < 0):
        raise ValueError(f"PrecisionReward floor must be finite and < 0, got {floor!r}")
    return float(sigma), float(weight), float(floor)


class PrecisionReward(gym.Wrapper):
    """Add ``weight · exp(−‖z1‖₁ / sigma)`` to the env's reward, ``z1`` the true angle error [rad] of ``info``.

    The env's tracking term ``−‖z1‖₁ / angle_scale`` has the same slope at 10° as at 0.1°, so once a policy
    tracks within a degree, better precision earns almost nothing next to the noise of the returns. This bonus
    is steep near zero error (slope ``weight/sigma``) and bounded (no incentive to end an episode early).

    ``floor`` bounds the shaped per-step reward below (default −100, the env's crash penalty): on the steps
    before a state diverges its rate term reaches −1e20 and more, and one such reward wrecks ``VecNormalize``'s
    return statistics (measured: return variance 1e44, then NaN weights).
    """

    def __init__(self, env: gym.Env, sigma: float = 0.02, weight: float = 1.0, floor: float = -100.0):
        super().__init__(env)
        self.sigma, self.weight, self.floor = _check_precision(sigma, weight, floor)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        bonus = float(precision_bonus(np.asarray(info["angle_error"])[None], self.sigma, self.weight)[0])
        info["reward/precision"] = bonus
        return obs, max(float(reward) + bonus, self.floor), terminated, truncated, info


class PrecisionRewardVec(VecEnvWrapper):
    """:class:`PrecisionReward` for a VecEnv over the native adapter (the true ``angle_error`` of every env is
    read as one array, :meth:`~quad_attitude_env.sb3_vec.QuadAttitudeSB3VecEnv.step_info`)."""

    def __init__(self, venv, sigma: float = 0.02, weight: float = 1.0, floor: float = -100.0):
        super().__init__(venv)
        self.sigma, self.weight, self.floor = _check_precision(sigma, weight, floor)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        bonus = precision_bonus(self.venv.step_info("angle_error"), self.sigma, self.weight)
        return obs, np.maximum(rew + bonus, self.floor).astype(np.float32), dones, infos


PrecisionReward.vec_wrapper = PrecisionRewardVec
