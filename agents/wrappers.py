"""The training wrappers of the plain agent (listed in the hyperparameter file's ``env_wrapper``), each written
once as a batched :class:`~agents.transform.Transform` and run on a gym env or a VecEnv by the adapters of
:mod:`agents.transform`; :func:`agents.load_agent` re-applies their features and action scaling at ``predict``
time (:mod:`agents.features`), so a loaded agent acts on the raw ``QuadAttitude-v0``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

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
from .transform import Memory, Transform, TransformEnv, TransformVecEnv, vec_scenario  # noqa: F401 - re-exported

_ACTION_BOX = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)


class ScaledAction(Transform):
    """Agent action ``u ∈ [−1, 1]³`` → env action ``clip(scale · u, −1, 1)``.

    The env's ±1 is the full torque authority (≈ 250 rad/s² in roll); a tuned cascade PID on ``default`` uses
    |a| < 0.07 (99th percentile 0.026), so an unscaled Gaussian policy spends its exploration noise on
    violent torques. ``scale`` (per axis or scalar, in (0, 1]) shrinks the agent's authority to what the task
    needs.
    """

    def __init__(self, scenario: Scenario, scale: float | list[float] = 0.2):
        super().__init__(scenario)
        self.scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
        """Per-axis factor (3,) from agent action to env action."""
        if not np.all((self.scale > 0) & (self.scale <= 1)):
            raise ValueError(f"scale must be in (0, 1], got {scale!r}")

    def action_space(self, space: spaces.Box) -> spaces.Box:
        return _ACTION_BOX

    def action(self, action: np.ndarray, memory: Memory) -> np.ndarray:
        return scale_action(action, self.scale).astype(np.float32)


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


class HistoryFeatures(Transform):
    """Give a memoryless policy the signals a cascade PID gets from its filters: the one-step change of the
    measured body rates (angular acceleration, the D term), a first-order lag of the applied actions with the
    nominal motor time constant (where the rotor torque is, which the observation's ``prev_action`` alone does
    not tell under motor lag; dt and the time constant are the scenario's: its control step and its nominal
    ``params.motor_tau``) and, with ``integral_tau`` [s], a leaky integral of the angle error (the I term:
    it sees the slowly varying disturbance torques and sensor-bias effects a memoryless policy cannot) and, with
    ``fine_scale`` [rad], the errors at fine resolution (``tanh(e/s)``, see :func:`history_features`).
    Appends :data:`N_HISTORY` (+ :data:`N_INTEGRAL`, + :func:`n_fine`) dims; :func:`agents.load_agent` re-applies it in
    ``predict`` with the memory carried in ``state``. Memory: ``{"history": (n, w)}``, the rows of
    :func:`history_features`."""

    def __init__(
        self,
        scenario: Scenario,
        integral_tau: float | None = None,
        fine_scale: float | None = None,
        delta_rates: bool = True,
        action_history: int = 0,
    ):
        super().__init__(scenario)
        self.history = HistorySpec.of(scenario, integral_tau, fine_scale, delta_rates, action_history)
        """What is computed (:class:`HistorySpec`)."""
        self.alpha, self.lam, self.integral_tau = self.history.alpha, self.history.lam, integral_tau

    def observation_space(self, space: spaces.Box) -> spaces.Box:
        return self.history.box(space)

    def start(self, obs, env, rows):
        feat, mem = self.history(obs, None, np.ones(len(obs), dtype=bool))
        return feat, {"history": mem}, {}

    def step(self, obs, reward, memory, action, env):
        feat, mem = self.history(obs, memory.get("history"), None)
        return feat, reward, {"history": mem}, {}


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


class PrecisionReward(Transform):
    """Add ``weight · exp(−‖z1‖₁ / sigma)`` to the env's reward, ``z1`` the true angle error [rad] (step info
    ``angle_error``); the gym form's ``info`` gains ``reward/precision``.

    The env's tracking term ``−‖z1‖₁ / angle_scale`` has the same slope at 10° as at 0.1°, so once a policy
    tracks within a degree, better precision earns almost nothing next to the noise of the returns. This bonus
    is steep near zero error (slope ``weight/sigma``) and bounded (no incentive to end an episode early).

    ``floor`` bounds the shaped per-step reward below (default −100, the env's crash penalty): on the steps
    before a state diverges its rate term reaches −1e20 and more, and one such reward wrecks ``VecNormalize``'s
    return statistics (measured: return variance 1e44, then NaN weights).
    """

    def __init__(self, scenario: Scenario, sigma: float = 0.02, weight: float = 1.0, floor: float = -100.0):
        super().__init__(scenario)
        self.sigma, self.weight, self.floor = _check_precision(sigma, weight, floor)

    def step(self, obs, reward, memory, action, env):
        bonus = precision_bonus(env.step_info("angle_error"), self.sigma, self.weight)
        reward = np.asarray(reward)
        return obs, np.maximum(reward + bonus, self.floor).astype(reward.dtype), memory, {"reward/precision": bonus}
