"""Section 7. a training recipe's env-steps/s (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import os
import time

import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

from .common import RESULTS

# ---- 7. training ---------------------------------------------------------------------------------------------------
TRAINING_RECIPES = ("fast", "fast_asymmetric", "ppo_imitation")


def training(repeats: int, iterations: int, recipes: tuple[str, ...] = TRAINING_RECIPES) -> None:
    cores = os.cpu_count() or 1
    print(f"\n== 7. training env-steps/s, wall clock (recipes {', '.join(recipes)}; {iterations} rollouts each; "
          f"torch on 1 thread and on all {cores} cores, as a run trained alone uses them) ==")  # fmt: skip
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.config import TrainConfig, algo_class, import_by_name, read_hyperparams, resolve
    from agents.training import make_vec_env

    for recipe in recipes:
        hp = read_hyperparams(recipe)
        cfg = resolve(TrainConfig(hyperparams=recipe), hp)
        kwargs = dict(hp.algo_kwargs)
        policy = kwargs.pop("policy")
        policy = import_by_name(policy) if "." in policy else policy
        per_rollout = hp.n_envs * int(kwargs.get("n_steps", 1))
        for threads in dict.fromkeys((1, cores)):
            torch.set_num_threads(threads)
            rates = []
            for _ in range(repeats):
                venv = make_vec_env(hp, cfg, hp.n_envs, None)
                if hp.normalize is not None:
                    venv = VecNormalize(venv, **hp.normalize)
                model = algo_class(cfg.algo)(policy, venv, seed=0, device="cpu", **kwargs)
                model.learn(per_rollout)  # warm-up: compilation, first resets
                update = [0.0]
                train = model.train

                def timed_train(train=train, update=update):
                    t = time.perf_counter()
                    train()
                    update[0] += time.perf_counter() - t

                model.train = timed_train
                t0 = time.perf_counter()
                model.learn(per_rollout * iterations, reset_num_timesteps=False)
                total = time.perf_counter() - t0
                steps = per_rollout * iterations
                rates.append((steps / total, steps / (total - update[0]), update[0] / total))
                venv.close()
            rate, collect, share = (float(np.median([r[k] for r in rates])) for k in range(3))
            RESULTS[f"training_{recipe}_{threads}t"] = rate
            print(
                f"{recipe:16s} {threads} thread{'s' if threads > 1 else ' '} {rate:9,.0f} env-steps/s   rollout "
                f"collection alone {collect:9,.0f} env-steps/s   gradient update {100 * share:4.1f} % of the time   "
                f"({hp.n_envs} envs x {kwargs.get('n_steps')} steps, batch {kwargs.get('batch_size')}, "
                f"{kwargs.get('n_epochs')} epochs)",
                flush=True,
            )
    torch.set_num_threads(1)
