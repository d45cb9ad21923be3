"""A learned policy as plain weights: ``<name>.npz`` (float64 arrays) plus ``<name>.policy.json`` (everything
else), loaded back without SB3 or torch into the same :class:`~agents.policy.LearnedAgent` /
:class:`~agents.residual_policy.ResidualPolicy`, whose deterministic actions are bit-identical to the SB3 model's
float64 path (:class:`~agents.inference.MlpMeanAction`).

The JSON holds: ``format`` and ``version``; ``agent`` — the network's layer activations, the action bounds,
``VecNormalize``'s clip and ε (mean and ``std = sqrt(var + ε)`` are arrays), the history-feature constants
(lag ``alpha``, integrator decay ``lambda``, ``fine_scale``, ``delta_rates``, ``action_history``), the
``ScaledAction`` factor and the privileged padding; ``residual`` — the base controller (class, parameters,
``dt``, torque scale, nominal inertia), ``beta``, whether the base action is observed; ``meta`` — the training
run's metadata; ``source`` — the model file exported and its sha256.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..inference import MlpMeanAction
from ..policy import LearnedAgent
from ..residual_policy import ResidualPolicy

FORMAT, VERSION = "quad-attitude-policy", 1
CONFIG_SUFFIX = ".policy.json"


def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename (no half-written result file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _agent_part(agent: LearnedAgent, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
    if type(agent) is not LearnedAgent or agent.mean_action is None:
        raise ValueError(f"{agent!r}: only a memoryless SB3 Gaussian MLP actor exports to plain weights")
    net = agent.mean_action
    for i, (wt, b, _) in enumerate(net._layers):
        arrays[f"{prefix}layer{i}_weight"] = np.ascontiguousarray(wt.T)  # (out, in), as torch stores it
        arrays[f"{prefix}layer{i}_bias"] = b
    arrays[f"{prefix}action_low"], arrays[f"{prefix}action_high"] = net.low, net.high
    if agent.obs_mean is not None:
        arrays[f"{prefix}obs_mean"], arrays[f"{prefix}obs_std"] = agent.obs_mean, agent.obs_std
    if agent.action_scale is not None:
        arrays[f"{prefix}action_scale"] = np.asarray(agent.action_scale, dtype=np.float64)
    return {
        "layers": len(net._layers),
        "activations": [a for _, _, a in net._layers],
        "squash": net.squash,
        "dims": list(net.dims),
        "normalize": None if agent.obs_mean is None else {"clip_obs": agent.clip_obs},
        "history": None
        if agent.history_alpha is None
        else {
            "alpha": agent.history_alpha,
            "lambda": agent.integral_lambda,
            "fine_scale": agent.fine_scale,
            "delta_rates": agent.delta_rates,
            "action_history": agent.action_history,
        },
        "privileged_dims": agent.privileged_dims,
    }


def _controller_part(ctrl: Any) -> dict[str, Any]:
    return {
        "class": type(ctrl).__name__,
        "params": ctrl.params.to_dict(),
        "dt": ctrl.dt,
        "torque_scale": [float(v) for v in ctrl.torque_scale],
        "inertia": None if ctrl.inertia is None else [float(v) for v in ctrl.inertia],
    }


def save(policy: Any, out: str | Path, name: str, source: str | Path | None = None) -> tuple[Path, Path]:
    """Write ``out/<name>.npz`` and ``out/<name>.policy.json`` for a learned agent or a residual policy
    (atomically); ``source`` is the model file it came from (its sha256 is recorded). Returns both paths."""
    arrays: dict[str, np.ndarray] = {}
    config: dict[str, Any] = {"format": FORMAT, "version": VERSION, "residual": None}
    if isinstance(policy, ResidualPolicy):
        config["agent"] = _agent_part(policy.agent, arrays, "agent/")
        config["residual"] = {
            "base": _controller_part(policy.base),
            "beta": policy.beta,
            "include_base_action": policy.include_base_action,
        }
        meta = policy.agent.meta
    elif isinstance(policy, LearnedAgent):
        config["agent"] = _agent_part(policy, arrays, "agent/")
        meta = policy.meta
    else:
        raise TypeError(f"plain weights are for learned policies, got {type(policy).__name__}")
    config["meta"] = meta
    config["source"] = None if source is None else {"file": Path(source).name, "sha256": sha256(source)}
    out = Path(out)
    npz, js = out / f"{name}.npz", out / f"{name}{CONFIG_SUFFIX}"

    def write_npz(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    _atomic_write(npz, write_npz)
    _atomic_write(js, lambda tmp: Path(tmp).write_text(json.dumps(config, indent=1, sort_keys=True) + "\n"))
    return npz, js


def _build_agent(cfg: dict[str, Any], arrays: Any, meta: dict[str, Any]) -> LearnedAgent:
    layers = [
        (arrays[f"agent/layer{i}_weight"], arrays[f"agent/layer{i}_bias"], cfg["activations"][i])
        for i in range(cfg["layers"])
    ]
    net = MlpMeanAction(layers, arrays["agent/action_low"], arrays["agent/action_high"], cfg.get("squash", False))
    hist = cfg["history"] or {}
    norm = cfg["normalize"]
    agent = LearnedAgent(
        None,
        None,
        10.0 if norm is None else norm["clip_obs"],
        meta=meta,
        action_scale=arrays["agent/action_scale"] if "agent/action_scale" in arrays else None,
        history_alpha=hist.get("alpha"),
        integral_lambda=hist.get("lambda"),
        fine_scale=hist.get("fine_scale"),
        delta_rates=hist.get("delta_rates", True),
        action_history=hist.get("action_history", 0),
        privileged_dims=cfg.get("privileged_dims", 0),
        mean_action=net,
    )
    if norm is not None:
        agent.obs_mean = np.array(arrays["agent/obs_mean"], dtype=np.float64)
        agent.obs_std = np.array(arrays["agent/obs_std"], dtype=np.float64)
    return agent


def _build_controller(cfg: dict[str, Any]) -> Any:
    from controllers.laws import law_of_class

    cls = law_of_class(cfg["class"]).cls
    return cls(
        cls.PARAMS.from_dict(cfg["params"]), dt=cfg["dt"], torque_scale=cfg["torque_scale"], inertia=cfg["inertia"]
    )


def config_path(npz: str | Path) -> Path:
    npz = Path(npz)
    return npz.with_name(npz.name[: -len(".npz")] + CONFIG_SUFFIX) if npz.name.endswith(".npz") else npz


def load(npz: str | Path) -> Any:
    """The policy exported to ``npz`` (its ``.policy.json`` beside it): a ``LearnedAgent`` or ``ResidualPolicy``."""
    npz = Path(npz)
    cfg_path = config_path(npz)
    if not cfg_path.exists():
        raise FileNotFoundError(f"{cfg_path} not found (the config written with {npz.name})")
    config = json.loads(cfg_path.read_text())
    if config.get("format") != FORMAT:
        raise ValueError(f"{cfg_path}: format must be {FORMAT!r}, got {config.get('format')!r}")
    if config.get("version") != VERSION:
        raise ValueError(f"{cfg_path}: version must be {VERSION}, got {config.get('version')!r}")
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    agent = _build_agent(config["agent"], arrays, config.get("meta") or {})
    res = config.get("residual")
    if res is None:
        return agent
    return ResidualPolicy(_build_controller(res["base"]), agent, res["beta"], res["include_base_action"])
