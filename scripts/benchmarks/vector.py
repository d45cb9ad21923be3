"""Section 2. the vector env against SyncVectorEnv, autoresets (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

from .common import RESULTS, pd_policy, record


# ---- 2. vector env -----------------------------------------------------------------------------------------------
def vector_rate(env, n_envs: int, steps: int, policy: Callable = pd_policy, seed: int = 0) -> float:
    """env-steps/s of a vector env over ``steps`` timed ``step`` calls."""
    obs, _ = env.reset(seed=seed)
    for _ in range(2):
        obs, *_ = env.step(policy(obs))
    pc = time.perf_counter
    total = 0.0
    for _ in range(steps):
        a = policy(obs)
        t0 = pc()
        obs, *_ = env.step(a)
        total += pc() - t0
    return n_envs * steps / total


def vector_env(repeats: int, sizes: list[int], sync_limit: int, quick: bool) -> None:
    print("\n== 2. vector env on one thread: env-steps/s (PD actions; timed step calls) ==")
    _against_sync(repeats, sizes, sync_limit, quick)
    _resets(repeats, quick)


def _against_sync(repeats: int, sizes: list[int], sync_limit: int, quick: bool) -> None:
    """The native vector env at each N against ``SyncVectorEnv`` over the single env (up to ``sync_limit``)."""
    print(f"{'N':>6} {'native':>12} {'(best)':>12} {'SyncVectorEnv':>14} {'native/sync':>12}")
    for n in sizes:
        steps = int(np.clip(200_000 // n if not quick else 40_000 // n, 10, 2000))
        venv = QuadAttitudeVectorEnv(n, num_threads=1)
        rates = [vector_rate(venv, n, steps) for _ in range(repeats)]
        native, best = float(np.median(rates)), float(np.max(rates))
        RESULTS[f"vector_native_N{n}"], RESULTS[f"vector_native_best_N{n}"] = native, best
        if n <= sync_limit:
            sync = gym.vector.SyncVectorEnv([lambda: gym.make("QuadAttitude-v0") for _ in range(n)])
            s_steps = int(np.clip(20_000 // n if not quick else 4_000 // n, 3, 500))
            srates = [vector_rate(sync, n, s_steps) for _ in range(max(1, repeats // 2))]
            srate = float(np.median(srates))
            sync.close()
            RESULTS[f"vector_sync_N{n}"] = srate
            RESULTS[f"vector_ratio_N{n}"] = native / srate
            print(f"{n:>6} {native:>12,.0f} {best:>12,.0f} {srate:>14,.0f} {native / srate:>11.1f}×", flush=True)
        else:
            print(f"{n:>6} {native:>12,.0f} {best:>12,.0f} {'(skipped)':>14} {'':>12}", flush=True)


def _resets(repeats: int, quick: bool) -> None:
    """At N = 1024: one autoreset's cost, a full episode cycle, and reset-bound runs with random actions."""
    n = 1024
    venv = QuadAttitudeVectorEnv(n, num_threads=1)
    venv.reset(seed=0)
    obs = np.empty((n, 19), dtype=np.float32)
    costs = []
    for i in range(max(5, repeats)):
        t0 = time.perf_counter()
        venv._reset_rows(np.array([i]), obs)  # what an autoreset inside step() does for one env
        costs.append(time.perf_counter() - t0)
    t_reset = float(np.median(costs))
    record("vector_reset_one_us", t_reset * 1e6, f"one autoreset (episode draw + fingerprint): {t_reset * 1e6:,.0f} µs")
    t_step = n / RESULTS["vector_native_N1024"]
    derived = n / (t_step + n / 1000 * t_reset)
    record(
        "vector_N1024_with_resets_derived",
        derived,
        f"N=1024 incl. autoresets of 1000-step episodes (derived: step + N/1000 resets): {derived:,.0f} env-steps/s",
    )
    cycle = QuadAttitudeVectorEnv(n, num_threads=1)
    steps = cycle.task.n_steps + 1  # one full episode of every env plus the (batched) autoreset step
    full = vector_rate(cycle, n, steps)
    record(
        "vector_N1024_full_cycle",
        full,
        f"N=1024 PD, {steps} steps = one 10 s episode per env + its batched autoreset (measured): "
        f"{full:,.0f} env-steps/s",
    )
    rng = np.random.default_rng(0)
    randoms = [rng.uniform(-1, 1, (n, 3)).astype(np.float32) for _ in range(16)]
    it = iter(range(10**9))

    def random_rate(env) -> float:
        """Median env-steps/s with random actions (episodes ~35 steps: reset-bound), the actions cycled."""
        runs = [vector_rate(env, n, 30 if quick else 100, lambda o: randoms[next(it) % 16]) for _ in range(repeats)]
        return float(np.median(runs))

    rand_rate = random_rate(venv)
    record(
        "vector_N1024_random_actions",
        rand_rate,
        f"N=1024 random actions (episodes ~35 steps, reset-bound, measured): {rand_rate:,.0f} env-steps/s",
    )
    rand_nofp = random_rate(QuadAttitudeVectorEnv(n, num_threads=1, fingerprints=False))
    record(
        "vector_N1024_random_actions_nofp",
        rand_nofp,
        f"N=1024 random actions, fingerprints=False (measured): {rand_nofp:,.0f} env-steps/s",
    )
