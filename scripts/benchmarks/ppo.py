"""Section 4. SB3 PPO with the native adapter and with DummyVecEnv (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

from .common import RESULTS


# ---- 4. PPO --------------------------------------------------------------------------------------------------------
def ppo(repeats: int, total: int) -> None:
    print(f"\n== 4. PPO training steps/s (SB3 PPO, MlpPolicy, n_steps=128, batch 256, {total} steps, 1 thread) ==")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv

    torch.set_num_threads(1)

    def learn_rate(make_venv, n_envs: int) -> tuple[float, float]:
        venv = make_venv(n_envs)
        venv.seed(0)
        model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=4, seed=0, device="cpu", verbose=0)
        t0 = time.perf_counter()
        model.learn(total)
        learn = model.num_timesteps / (time.perf_counter() - t0)  # whole rollouts: may exceed ``total``
        # rollout collection alone (policy forward + env), the part the env can speed up
        obs = venv.reset()
        t0 = time.perf_counter()
        steps = 0
        while steps < total // 2:
            with torch.no_grad():
                actions, _, _ = model.policy(torch.as_tensor(obs))
            obs, _, _, _ = venv.step(np.clip(actions.numpy(), -1, 1))
            steps += n_envs
        collect = steps / (time.perf_counter() - t0)
        venv.close()
        return learn, collect

    makers = {
        "DummyVecEnv(8)": (lambda n: DummyVecEnv([lambda: gym.make("QuadAttitude-v0") for _ in range(n)]), 8),
        "native adapter(8)": (lambda n: QuadAttitudeSB3VecEnv(n), 8),
        "native adapter(64)": (lambda n: QuadAttitudeSB3VecEnv(n), 64),
    }
    base = None
    for name, (make, n) in makers.items():
        runs = [learn_rate(make, n) for _ in range(repeats)]
        learn, collect = float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))
        key = name.replace(" ", "_").replace("(", "_").replace(")", "")
        RESULTS[f"ppo_learn_{key}"], RESULTS[f"ppo_collect_{key}"] = learn, collect
        base = base or learn
        print(
            f"{name:20s} learn {learn:8,.0f} steps/s ({learn / base:4.2f}× DummyVecEnv)   "
            f"rollout collection only {collect:9,.0f} steps/s",
            flush=True,
        )
