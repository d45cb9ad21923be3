"""Loading a trained agent: a shipped name, a run directory or a ``.zip`` becomes a :class:`LearnedAgent` (or its
recurrent or residual form) with the training wrappers re-applied."""

from __future__ import annotations

import json
import pickle
import warnings
from pathlib import Path

from .policy import BUILTIN, PRETRAINED_DIR, LearnedAgent
from .recurrent import RecurrentAgent


def agent_class(algo: str) -> type[LearnedAgent]:
    """The agent class for an SB3 class name: :class:`~agents.recurrent.RecurrentAgent` for ``RecurrentPPO``
    (LSTM state carried in ``state``), else :class:`LearnedAgent`."""
    if algo == "RecurrentPPO":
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


SOURCES = ("auto", "weights", "zip")
"""What :func:`load_agent` reads: ``"auto"`` the plain weights exported beside the model when they are there and
match it (else the model), ``"weights"`` only plain weights, ``"zip"`` always the SB3 model."""


def _weights_beside(zip_path: Path) -> Path | None:
    """``<stem>.npz`` beside ``zip_path`` if it and its config exist and were exported from this very file."""
    from .export import weights

    npz = zip_path.with_suffix(".npz")
    cfg = weights.config_path(npz)
    if not (npz.exists() and cfg.exists()):
        return None
    source = json.loads(cfg.read_text()).get("source") or {}
    if source.get("sha256") != weights.sha256(zip_path):
        warnings.warn(f"{npz} was exported from another {zip_path.name}; loading the model instead", stacklevel=3)
        return None
    return npz


SB3_MODULES = ("torch", "stable_baselines3")
"""What reading an SB3 ``.zip`` model (and its pickled ``VecNormalize``) imports: the ``[train]`` extra's."""


def reads_sb3_model(path_or_name: str | Path, source: str = "auto") -> bool:
    """Whether :func:`load_agent` of ``path_or_name`` reads an SB3 ``.zip`` (needs torch and SB3, the ``[train]``
    extra) rather than plain weights: a shipped name or saved agent without a matching ``.npz`` beside its
    model, or ``source="zip"``. False for anything that is not a saved agent (load_agent says why it fails)."""
    if str(path_or_name).endswith(".npz"):
        return False
    try:
        zip_path, _, _ = _resolve(path_or_name)
    except FileNotFoundError:
        return False
    if zip_path.suffix != ".zip":
        return False
    return source == "zip" or (source == "auto" and _weights_beside(zip_path) is None)


def require_sb3(path_or_name: str | Path, source: str = "auto", command: bool = False) -> None:
    """:func:`~quad_attitude_env.extras.require_extra` of ``[train]`` when loading ``path_or_name`` reads an SB3
    ``.zip`` (:func:`reads_sb3_model`); ``command=True`` for a command's check before its work (one line, exit 2),
    else :class:`~quad_attitude_env.extras.MissingExtra`."""
    if reads_sb3_model(path_or_name, source):
        from quad_attitude_env.extras import require_extra

        require_extra("train", f"loading the SB3 model {path_or_name}", SB3_MODULES, command=command)


def load_agent(path_or_name: str | Path, device: str = "cpu", source: str = "auto"):
    """Load a trained agent: ``"ppo"``, ``"residual"`` (the shipped models), a run directory, a ``.zip``
    (its ``<stem>_vecnormalize.pkl``/``vecnormalize.pkl`` and ``<stem>.json``/``meta.json`` beside it) or an
    exported ``.npz`` (:mod:`agents.export.weights`; no torch). With ``source="auto"`` (see :data:`SOURCES`) a
    model with plain weights exported beside it is loaded from them, without SB3 or torch (deterministic
    ``predict`` only); reading the model itself needs the ``[train]`` extra
    (:class:`~quad_attitude_env.extras.MissingExtra` without it). Residual runs (``meta["kind"] == "residual"``)
    come back as a :class:`~agents.residual_policy.ResidualPolicy` with the base controller rebuilt from the recorded
    configuration."""
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if str(path_or_name).endswith(".npz"):
        from .export import weights

        return weights.load(path_or_name)
    zip_path, vn_path, meta_path = _resolve(path_or_name)
    npz = _weights_beside(zip_path) if source != "zip" else None
    if npz is not None:
        from .export import weights

        return weights.load(npz)
    if source == "weights":
        raise FileNotFoundError(f"no plain weights exported beside {zip_path} (scripts/export.py --format npz)")
    from quad_attitude_env.extras import require_extra

    require_extra("train", f"loading the SB3 model {zip_path}", SB3_MODULES)
    from .config import algo_class

    meta = json.loads(meta_path.read_text()) if meta_path else {}
    custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.2}
    model = algo_class(meta.get("algo", "PPO")).load(zip_path, device=device, custom_objects=custom)
    vn = None
    if vn_path is not None:
        with open(vn_path, "rb") as f:
            vn = pickle.load(f)
    return agent_from(model, vn, meta)


def agent_from(model, vecnormalize, meta: dict):
    """The agent of an SB3 ``model`` with its ``VecNormalize`` (or None) and a run's ``meta`` (``env_wrapper``,
    ``env_kwargs``, ``algo``, ``kind``, ``residual``): what :func:`load_agent` returns for a saved run, and what the
    learning curve evaluates during training."""
    obs_rms, clip_obs, eps = None, 10.0, 1e-8
    if vecnormalize is not None:
        if vecnormalize.norm_obs:
            obs_rms = vecnormalize.obs_rms
        clip_obs, eps = vecnormalize.clip_obs, vecnormalize.epsilon
    scale, alpha, lam, fine, drates, past, privileged = None, None, None, None, True, 0, 0
    for k, (name, kwargs) in enumerate(meta.get("env_wrapper", [])):
        if name.endswith("ScaledAction"):
            scale = kwargs.get("scale", 0.2)
        elif name.endswith("HistoryFeatures"):
            from quad_attitude_env import make_scenario

            from .features import integral_lambda, lag_coefficient
            from .residual_policy import training_env_kwargs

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
        from .residual_policy import ResidualPolicy, residual_kwargs_from_meta

        return ResidualPolicy.from_config(agent, **residual_kwargs_from_meta(meta))
    return agent
