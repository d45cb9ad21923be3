"""Learned agents behind the controllers' ``predict`` interface, and :func:`load_agent`."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from .inference import MlpMeanAction

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
BUILTIN = {"ppo": "ppo_default", "residual": "residual_default", "residual_pid": "residual_pid_default"}
"""Names of the shipped models in ``agents/pretrained/``."""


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
    ):
        self.model = model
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
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.mean_action = MlpMeanAction.from_model(model)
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
            from .wrappers import history_features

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
        else:
            action, _ = self.model.predict(self.normalize(obs), deterministic=deterministic)
        if self.action_scale is not None:
            from .wrappers import scale_action

            return scale_action(action, self.action_scale).astype(np.float32), state
        return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0).astype(np.float32), state

    def __repr__(self) -> str:
        return f"LearnedAgent({self.meta.get('kind', 'ppo')}, steps={self.meta.get('num_timesteps')})"


def agent_class(algo: str) -> type[LearnedAgent]:
    """The agent class for an SB3 class name: :class:`~agents.recurrent.RecurrentAgent` for ``RecurrentPPO``
    (LSTM state carried in ``state``), else :class:`LearnedAgent`."""
    if algo == "RecurrentPPO":
        from .recurrent import RecurrentAgent

        return RecurrentAgent
    return LearnedAgent


def _resolve(path_or_name: str | Path) -> tuple[Path, Path | None, Path | None]:
    """(model.zip, vecnormalize.pkl or None, meta.json or None) for a built-in name, a run dir or a zip."""
    p = Path(path_or_name)
    if str(path_or_name) in BUILTIN:
        p = PRETRAINED_DIR / f"{BUILTIN[str(path_or_name)]}.zip"
    elif p.is_dir():
        p = p / "model.zip"
    elif p.suffix != ".zip" and p.with_suffix(".zip").exists():
        p = p.with_suffix(".zip")
    if not p.exists():
        raise FileNotFoundError(f"no model at {p} (built-in names: {sorted(BUILTIN)})")
    candidates_vn = [p.with_name(f"{p.stem}_vecnormalize.pkl"), p.with_name("vecnormalize.pkl")]
    candidates_meta = [p.with_name(f"{p.stem}.json"), p.with_name("meta.json")]
    vn = next((c for c in candidates_vn if c.exists()), None)
    meta = next((c for c in candidates_meta if c.exists()), None)
    return p, vn, meta


def load_agent(path_or_name: str | Path, device: str = "cpu"):
    """Load a trained agent: ``"ppo"``, ``"residual"`` (the shipped models), a run directory, or a ``.zip``
    (its ``<stem>_vecnormalize.pkl``/``vecnormalize.pkl`` and ``<stem>.json``/``meta.json`` beside it).
    Residual runs (``meta["kind"] == "residual"``) come back as a :class:`~agents.residual.ResidualPolicy`
    with the base controller rebuilt from the recorded configuration."""
    from .config import algo_class

    zip_path, vn_path, meta_path = _resolve(path_or_name)
    meta = json.loads(meta_path.read_text()) if meta_path else {}
    custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.2}
    model = algo_class(meta.get("algo", "PPO")).load(zip_path, device=device, custom_objects=custom)
    obs_rms, clip_obs, eps = None, 10.0, 1e-8
    if vn_path is not None:
        with open(vn_path, "rb") as f:
            vn = pickle.load(f)
        if vn.norm_obs:
            obs_rms = vn.obs_rms
        clip_obs, eps = vn.clip_obs, vn.epsilon
    scale, alpha, lam, fine, drates, past, privileged = None, None, None, None, True, 0, 0
    for k, (name, kwargs) in enumerate(meta.get("env_wrapper", [])):
        if name.endswith("ScaledAction"):
            scale = kwargs.get("scale", 0.2)
        elif name.endswith("HistoryFeatures"):
            from quad_attitude_env import make_scenario

            from .residual import training_env_kwargs
            from .wrappers import integral_lambda, lag_coefficient

            env_kwargs = training_env_kwargs(meta)
            scenario = make_scenario(env_kwargs.pop("scenario", "default"), **env_kwargs)
            alpha = lag_coefficient(scenario.dt, scenario.params.motor_tau)  # the training env's, as in training
            lam = integral_lambda(scenario.dt, kwargs.get("integral_tau"))
            fine = kwargs.get("fine_scale")
            drates = bool(kwargs.get("delta_rates", True))
            past = int(kwargs.get("action_history", 0))
        elif name.endswith("PrivilegedObservation"):
            from .asymmetric import N_PRIVILEGED

            privileged = N_PRIVILEGED
        elif name.endswith("PrecisionReward"):
            continue  # training-time reward shaping only
        elif name.endswith("ResidualWrapper"):
            if k != 0:
                raise ValueError("ResidualWrapper must be the first (innermost) env_wrapper")
        else:
            raise ValueError(f"load_agent cannot re-apply the training wrapper {name!r}")
    agent = agent_class(meta.get("algo", "PPO"))(
        model,
        obs_rms,
        clip_obs,
        eps,
        meta,
        action_scale=scale,
        history_alpha=alpha,
        integral_lambda=lam,
        fine_scale=fine,
        delta_rates=drates,
        action_history=past,
        privileged_dims=privileged,
    )
    if meta.get("kind") == "residual":
        from .residual import ResidualPolicy, residual_kwargs_from_meta

        return ResidualPolicy.from_config(agent, **residual_kwargs_from_meta(meta))
    return agent
