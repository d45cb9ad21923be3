"""Warm start of a PPO run by imitating a classical controller on the run's own envs (DAgger).

Round 0 rolls the teacher out (its actions plus Gaussian exploration noise, so the data holds recoveries from
small deviations); each later round rolls the current student out and labels the states it visits with the
teacher's action (DAgger). After every round the actor's mean is fitted to all labels so far (MSE) and the
critic to the discounted returns of the collected rewards. The run's ``VecNormalize`` statistics are
accumulated on the same data, so PPO starts with the statistics the imitation was fitted under.

The student sees the run's wrapped observation (history features and all); the teacher sees the raw env
observation, the prefix of it. Its action ``a`` is mapped into the student's action space through the run's
:class:`~agents.wrappers.ScaledAction` (``clip(a / scale, −1, 1)``), or, in a residual run, into the correction
that takes the base there (``clip((a − base) / β, −1, 1)``, :class:`~agents.residual.ResidualWrapper`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecNormalize, unwrap_vec_wrapper

from .residual import ResidualWrapper, make_base
from .transform import TransformVecEnv, vec_scenario
from .wrappers import ScaledAction


def _discounted(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """Per-env discounted return-to-go of (T, n) rewards, restarting after each done (0 after the data ends)."""
    ret = np.zeros_like(rewards)
    acc = np.zeros(rewards.shape[1])
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc * (1.0 - dones[t])
        ret[t] = acc
    return ret


def imitate(
    model: Any,
    teacher: str = "pid",
    preset: str = "tuned",
    steps: int = 200_000,
    rounds: int = 2,
    noise: float = 0.05,
    epochs: int = 10,
    batch_size: int = 1024,
    learning_rate: float = 1e-3,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit ``model``'s policy (a fresh SB3 PPO, plain or residual, on its training VecEnv) to ``teacher`` (a
    residual base name: ``"pid"`` or ``"ppn_pi"``, with its parameter ``preset``): ``rounds`` rounds of
    ``steps`` env steps each (over all envs). ``noise`` is the std of the Gaussian noise added to the acting
    policy's action [student action units]; the critic is fitted to discounted returns of the normalized
    rewards (as PPO's value targets). Returns a provenance record (settings, per-round imitation MSE on all
    labels so far, wall time [s])."""
    import torch as th

    for name, value in (("steps", steps), ("rounds", rounds), ("epochs", epochs), ("batch_size", batch_size)):
        if int(value) != value or value < 1:
            raise ValueError(f"imitation {name} must be an integer >= 1, got {value!r}")
    if not noise >= 0:
        raise ValueError(f"imitation noise must be >= 0, got {noise!r}")
    start = time.time()
    venv = model.get_env()
    vn = unwrap_vec_wrapper(venv, VecNormalize)
    pipeline = unwrap_vec_wrapper(venv, TransformVecEnv)
    residual = None if pipeline is None else pipeline.find(ResidualWrapper)
    scaled = None if pipeline is None else pipeline.find(ScaledAction)
    scale = np.ones(3) if scaled is None else scaled.scale
    raw_dim = venv.unwrapped.observation_space.shape[0]

    import gymnasium as gym

    probe = gym.make("QuadAttitude-v0", scenario=vec_scenario(venv))
    expert = make_base(probe, teacher, preset)
    probe.close()

    rng = np.random.default_rng(seed)
    n = venv.num_envs
    policy = model.policy
    optim = th.optim.Adam(policy.parameters(), lr=learning_rate)
    per_round = max(1, int(steps) // n)
    data_obs, data_act, data_ret = [], [], []
    mse = []
    for rnd in range(int(rounds)):
        obs = venv.reset()
        state, started = None, np.ones(n, dtype=bool)
        obs_buf = np.empty((per_round, n, venv.observation_space.shape[0]), np.float32)
        act_buf = np.empty((per_round, n, 3), np.float32)
        rew_buf = np.empty((per_round, n))
        done_buf = np.empty((per_round, n))
        for t in range(per_round):
            original = vn.get_original_obs() if vn is not None else obs
            a, state = expert.predict(original[:, :raw_dim], state=state, episode_start=started)
            a = np.asarray(a, dtype=np.float64)
            if residual is not None:
                a = (a - residual.base_action(pipeline.memory(residual))) / residual.beta
            label = np.clip(a / scale, -1.0, 1.0)
            obs_buf[t], act_buf[t] = original, label
            if rnd == 0:
                act = label
            else:
                with th.no_grad():
                    act = policy.get_distribution(th.as_tensor(obs)).distribution.mean.numpy()
            act = np.clip(act + noise * rng.standard_normal(act.shape), -1.0, 1.0).astype(np.float32)
            obs, rew, dones, _ = venv.step(act)
            rew_buf[t] = vn.get_original_reward() if vn is not None else rew
            done_buf[t] = dones
            started = np.asarray(dones, dtype=bool)
        norm_rew = vn.normalize_reward(rew_buf) if vn is not None else rew_buf
        ret = _discounted(norm_rew, done_buf, model.gamma)
        keep = per_round - min(per_round // 2, int(3 / (1 - model.gamma)))  # the tail lacks its future reward
        data_obs.append(obs_buf.reshape(-1, obs_buf.shape[-1]))
        data_act.append(act_buf.reshape(-1, 3))
        data_ret.append(np.where(np.arange(per_round)[:, None] < keep, ret, np.nan).reshape(-1))
        x_all = np.concatenate(data_obs)
        x = th.as_tensor(vn.normalize_obs(x_all) if vn is not None else x_all, dtype=th.float32)
        y = th.as_tensor(np.concatenate(data_act), dtype=th.float32)
        r = th.as_tensor(np.concatenate(data_ret), dtype=th.float32)
        gen = th.Generator().manual_seed(seed + rnd)
        policy.set_training_mode(True)
        for _ in range(int(epochs)):
            for idx in th.randperm(len(x), generator=gen).split(int(batch_size)):
                dist = policy.get_distribution(x[idx])
                loss = ((dist.distribution.mean - y[idx]) ** 2).mean()
                valid = ~th.isnan(r[idx])
                if valid.any():
                    value = policy.predict_values(x[idx][valid]).squeeze(-1)
                    loss = loss + 0.5 * ((value - r[idx][valid]) ** 2).mean()
                optim.zero_grad()
                loss.backward()
                optim.step()
        policy.set_training_mode(False)
        with th.no_grad():
            mse.append(float(((policy.get_distribution(x).distribution.mean - y) ** 2).mean()))
    venv.reset()
    return {
        "teacher": teacher,
        "preset": preset,
        "params": {k: np.asarray(v).tolist() for k, v in expert.params.to_dict().items()},
        "steps_per_round": per_round * n,
        "rounds": int(rounds),
        "noise": float(noise),
        "epochs": int(epochs),
        "action_mse": mse,
        "wall_s": round(time.time() - start, 1),
    }
