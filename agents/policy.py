"""A trained SB3 model behind the controllers' ``predict`` interface (:class:`LearnedAgent`); loading is
:mod:`agents.loading`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .inference import MlpMeanAction

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
BUILTIN = {
    "ppo": "ppo_default",
    "residual": "residual_default",
    "residual_pid": "residual_pid_default",
}
"""The shipped agents: built-in name → model stem in ``agents/pretrained/``, in listing order (the one list of
these names; the evaluation reads it through :mod:`agents.policies`). Each is the seed a fixed rule picked from a
5-seed study, recorded in its JSON's ``study``: ``ppo`` (PPO warm-started by imitating the tuned PID, then refined
with delay-randomized envs and delay-aware selection: ``fast_imitation``), ``residual`` (a full-authority
correction on the tuned PPN-PI started the same way: ``fast_residual_imitation``) and ``residual_pid`` (a
zero-initialized correction of bounded authority on the tuned PID: ``robust_residual_pid``). The earlier
single-run agents ``ppo_dagger_default`` and ``residual_dagger_default`` stay loadable by path
(``agents/pretrained/<stem>.zip``)."""


class LearnedAgent:
    """An SB3 model plus its ``VecNormalize`` observation statistics, applied inside :meth:`predict`.

    ``predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)`` as SB3's
    ``PolicyPredictor``: one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)`` of *raw* env observations;
    actions are float32 inside ``[-1, 1]``. With a training-time ``HistoryFeatures`` the wrapper's memory is carried
    in ``state`` (reset where ``episode_start`` is True); otherwise ``state`` is passed through.
    Evaluation uses ``deterministic=True`` (the Gaussian mean, clipped). For the SB3 MLP policies this package
    trains, that mean is :attr:`mean_action` (:class:`~agents.inference.MlpMeanAction`: float64, each row's
    action independent of the batch size, bit for bit); other models use their own torch ``predict``.
    """

    def __init__(
        self,
        model: Any,
        obs_rms: Any = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        meta: dict[str, Any] | None = None,
        action_scale: Any = None,
        history_alpha: float | None = None,
        integral_lambda: float | None = None,
        fine_scale: float | None = None,
        delta_rates: bool = True,
        action_history: int = 0,
        privileged_dims: int = 0,
        mean_action: MlpMeanAction | None = None,
    ):
        if model is None and mean_action is None:
            raise ValueError("LearnedAgent needs a model or a mean_action")
        self.model = model
        """The SB3 model, or None for an agent loaded from its plain weights (:mod:`agents.export.weights`)."""
        self.privileged_dims = int(privileged_dims)
        """Dims of a training-time :class:`~agents.asymmetric.PrivilegedObservation` (the critic's input, masked
        from the actor): ``predict`` pads the observation with that many zeros."""
        self.action_history = int(action_history)
        """``action_history`` of a training-time ``HistoryFeatures`` (past actions appended), 0 if none."""
        self.history_alpha = history_alpha
        """Lag coefficient of a training-time :class:`~agents.wrappers.HistoryFeatures` (re-applied here, with
        its memory carried in ``state``), or None."""
        self.integral_lambda = integral_lambda
        """Decay of the leaky angle-error integrator of a training-time ``HistoryFeatures(integral_tau=...)``,
        or None."""
        self.fine_scale = fine_scale
        """``fine_scale`` of a training-time ``HistoryFeatures`` (fine-resolution error features), or None."""
        self.delta_rates = bool(delta_rates)
        self.action_scale = None if action_scale is None else np.asarray(action_scale, dtype=np.float64)
        """Per-axis factor of a training-time :class:`~agents.wrappers.ScaledAction` (re-applied here)."""
        self.meta = dict(meta or {})
        if obs_rms is not None:
            self.obs_mean = np.asarray(obs_rms.mean, dtype=np.float64).copy()
            self.obs_std = np.sqrt(np.asarray(obs_rms.var, dtype=np.float64) + epsilon)
        else:
            self.obs_mean = self.obs_std = None
        self.clip_obs = float(clip_obs)
        self.observation_space = getattr(model, "observation_space", None)
        self.action_space = getattr(model, "action_space", None)
        self.mean_action = mean_action if mean_action is not None else MlpMeanAction.from_model(model)
        """The batch-invariant deterministic action of ``model``, or None (then ``model.predict`` is used)."""

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float64)
        if self.obs_mean is None:
            return obs.astype(np.float32)
        return np.clip((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs).astype(np.float32)

    @property
    def stateful(self) -> bool:
        return self.history_alpha is not None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        if self.history_alpha is not None:
            from .features import history_features

            batch, state = history_features(
                obs[None] if single else obs,
                state,
                episode_start,
                self.history_alpha,
                self.integral_lambda,
                self.fine_scale,
                self.delta_rates,
                self.action_history,
            )
            obs = batch[0] if single else batch
        if self.privileged_dims:
            obs = np.concatenate([obs, np.zeros((*obs.shape[:-1], self.privileged_dims), np.float32)], axis=-1)
        if deterministic and self.mean_action is not None:
            x = self.normalize(obs)
            action = self.mean_action(x[None] if single else x)
            action = action[0] if single else action
        elif self.model is None:
            raise ValueError("an agent loaded from its plain weights acts deterministically only (deterministic=True)")
        else:
            action, _ = self.model.predict(self.normalize(obs), deterministic=deterministic)
        if self.action_scale is not None:
            from .features import scale_action

            return scale_action(action, self.action_scale).astype(np.float32), state
        return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0).astype(np.float32), state

    def jacobians(self, observation, state):
        """:class:`controllers.linear.Jacobians` of the deterministic action at one env observation (19,) and
        ``state`` (:func:`agents.linearization.learned_jacobians`: the chain rule through the numpy path); a model
        without a numpy mean action (:attr:`mean_action` None) is linearized by finite differences of ``predict``."""
        if self.mean_action is None:
            from controllers.linear import finite_difference_jacobians

            return finite_difference_jacobians(self, observation, state)
        from .linearization import learned_jacobians

        return learned_jacobians(self, observation, state)

    def __repr__(self) -> str:
        return f"LearnedAgent({self.meta.get('kind', 'ppo')}, steps={self.meta.get('num_timesteps')})"
