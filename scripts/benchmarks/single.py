"""Section 1. the single env against Pendulum-v1 (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

from .common import RESULTS, pd_policy, record, timed_steps


# ---- 1. single env ---------------------------------------------------------------------------------------------
def single_env(repeats: int, n: int) -> None:
    print("\n== 1. single env: gym.make(...).step, µs per call (resets and policy excluded) ==")
    pend = gym.make("Pendulum-v1")
    quad = gym.make("QuadAttitude-v0")
    space = pend.action_space
    space.seed(0)
    timed_steps(pend, lambda o: space.sample(), 200)  # warm-up (loads the numba kernels, fills caches)
    timed_steps(quad, pd_policy, 200)
    t_p, t_q = [], []
    for _ in range(repeats):
        t_p.append(timed_steps(pend, lambda o: space.sample(), n))
        t_q.append(timed_steps(quad, pd_policy, n))
    t_p, t_q = np.array(t_p), np.array(t_q)
    ratio = float(np.median(t_q / t_p))
    RESULTS["single_step_ratio_best"] = float(t_q.min() / t_p.min())
    record("pendulum_step_us", np.median(t_p) * 1e6, f"Pendulum-v1 step            {np.median(t_p) * 1e6:8.2f} µs")
    record(
        "quad_step_us",
        np.median(t_q) * 1e6,
        f"QuadAttitude-v0 step        {np.median(t_q) * 1e6:8.2f} µs  (backend {quad.unwrapped.task.backend})",
    )
    record(
        "single_step_ratio",
        ratio,
        f"ratio quad / pendulum       {ratio:8.2f}   (target ≤ 1.0; best/best {RESULTS['single_step_ratio_best']:.2f})",
    )
    space_q = quad.action_space
    space_q.seed(0)
    t_r = np.median([timed_steps(quad, lambda o: space_q.sample(), n) for _ in range(max(1, repeats // 2))])
    record("quad_step_random_us", t_r * 1e6, f"QuadAttitude-v0 step, random actions {t_r * 1e6:8.2f} µs")

    resets_q, resets_p = [], []
    for i in range(max(5, repeats)):
        t0 = time.perf_counter()
        quad.reset(seed=i)
        resets_q.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        pend.reset(seed=i)
        resets_p.append(time.perf_counter() - t0)
    r_q, r_p = np.median(resets_q) * 1e6, np.median(resets_p) * 1e6
    record("quad_reset_us", r_q, f"QuadAttitude-v0 reset       {r_q:8.0f} µs")
    record("pendulum_reset_us", r_p, f"Pendulum-v1 reset           {r_p:8.0f} µs")

    quad_np = gym.make("QuadAttitude-v0")
    quad_np.unwrapped.task.backend = "numpy"
    t_np = np.median([timed_steps(quad_np, pd_policy, max(200, n // 10)) for _ in range(max(1, repeats // 2))])
    record("quad_step_numpy_us", t_np * 1e6, f"QuadAttitude-v0 step, numpy backend {t_np * 1e6:8.1f} µs")
