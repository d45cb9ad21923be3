"""Start a training run from a trained agent (fine-tuning on another scenario), exactly where it left off."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np


def _scale(wrappers: list) -> float | None:
    for name, kwargs in wrappers:
        if name.endswith("ScaledAction"):
            return float(np.mean(kwargs.get("scale", 0.2)))
    return None


def warm_start(model: Any, source: str | Path, wrappers: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """Load the policy weights and ``VecNormalize`` statistics of ``source`` (a built-in name, run directory or
    ``.zip``, see :func:`agents.load_agent`) into the fresh ``model``, whose env uses ``wrappers``.

    The networks and observation layout must be the same; a different :class:`~agents.wrappers.ScaledAction`
    scale is absorbed exactly: the action layer and the Gaussian's std are multiplied by ``old / new`` (and
    ``log_std`` shifted by its log), so the warm-started policy applies the same env actions as the source (up
    to the source's action clip, which moves out to ``new``). Returns a provenance record."""
    import torch as th
    from stable_baselines3 import PPO

    from .loading import _resolve

    zip_path, vn_path, meta_path = _resolve(source)
    meta = json.loads(meta_path.read_text()) if meta_path else {}
    src = PPO.load(zip_path, device="cpu", custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})
    if src.observation_space.shape != model.observation_space.shape:
        raise ValueError(
            f"init_from {source}: observation shape {src.observation_space.shape} differs from the run's "
            f"{model.observation_space.shape}"
        )
    model.policy.load_state_dict(src.policy.state_dict())
    old, new = _scale(meta.get("env_wrapper", [])), _scale(wrappers)
    ratio = 1.0 if old is None or new is None else old / new
    with th.no_grad():
        model.policy.action_net.weight.mul_(ratio)
        model.policy.action_net.bias.mul_(ratio)
        model.policy.log_std.add_(math.log(ratio))
    vn = model.get_vec_normalize_env()
    if vn is not None and vn_path is not None:
        with open(vn_path, "rb") as f:
            saved = pickle.load(f)
        vn.obs_rms, vn.ret_rms = saved.obs_rms, saved.ret_rms
    return {
        "source": str(zip_path),
        "source_num_timesteps": meta.get("num_timesteps"),
        "source_wall_time_s": meta.get("wall_time_s"),
        "action_scale": [old, new],
    }
