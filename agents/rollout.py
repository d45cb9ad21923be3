"""A minimal seeded rollout for learning curves and provenance summaries (the package's full evaluation lives
in :mod:`quad_attitude_env.evaluation`; this one only needs ``predict`` and ``info["angle_error"]``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np


def rollout(policy: Any, env: gym.Env, seed: int, deterministic: bool = True) -> dict[str, float]:
    """One episode from ``env.reset(seed=seed)``. Returns the per-axis RMSE of the true angle error [deg] over
    the episode and their mean over the three axes (``rmse_deg``, as in the evaluation summaries), the return
    and the length."""
    obs, _ = env.reset(seed=seed)
    state, start = None, np.ones((1,), dtype=bool)
    errs, ret, done, terminated = [], 0.0, False, False
    while not done:
        action, state = policy.predict(obs, state=state, episode_start=start, deterministic=deterministic)
        start = np.zeros((1,), dtype=bool)
        obs, reward, terminated, truncated, info = env.step(action)
        errs.append(np.asarray(info["angle_error"], dtype=float))
        ret += float(reward)
        done = terminated or truncated
    e = np.rad2deg(np.asarray(errs))
    per_axis = np.sqrt(np.mean(e**2, axis=0))
    return {
        "rmse_deg": float(per_axis.mean()),
        "rmse_roll_deg": float(per_axis[0]),
        "rmse_pitch_deg": float(per_axis[1]),
        "rmse_yaw_deg": float(per_axis[2]),
        "return": ret,
        "length": len(errs),
        "terminated": bool(terminated),
    }


def evaluate_seeds(policy: Any, make_env: Callable[[], gym.Env], seeds: Sequence[int]) -> list[dict[str, float]]:
    env = make_env()
    try:
        return [rollout(policy, env, int(s)) for s in seeds]
    finally:
        env.close()


def summarize(results: list[dict[str, float]]) -> dict[str, float]:
    keys = ("rmse_deg", "rmse_roll_deg", "rmse_pitch_deg", "rmse_yaw_deg", "return", "length")
    out = {k: float(np.mean([r[k] for r in results])) for k in keys}
    out["terminations"] = int(sum(r["terminated"] for r in results))
    out["episodes"] = len(results)
    return out
