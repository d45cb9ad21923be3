"""Section 3. the classical controllers' predict (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

from .common import RESULTS


# ---- 3. controllers ----------------------------------------------------------------------------------------------
def controllers(repeats: int, n_calls: int) -> None:
    print("\n== 3. controllers: predict µs per call (1 env) and per env (N = 1024) ==")
    try:
        from controllers import CascadePID, PPNPICascade
    except ImportError as exc:  # pragma: no cover
        print(f"skipped: controllers not importable ({exc})")
        return
    env = gym.make("QuadAttitude-v0")
    obs1, _ = env.reset(seed=0)
    venv = QuadAttitudeVectorEnv(1024, num_threads=1)
    obs_n, _ = venv.reset(seed=0)
    for name, cls in (("PPN-PI", PPNPICascade), ("PID", CascadePID)):
        ctrl = cls.from_env(env)
        one, batch = [], []
        for _ in range(repeats):
            state, start = None, np.array([True])
            ctrl.predict(obs1, state, start)
            t0 = time.perf_counter()
            for _ in range(n_calls):
                _, state = ctrl.predict(obs1, state, start)
                start = np.array([False])
            one.append((time.perf_counter() - t0) / n_calls)
            state, start = None, np.ones(1024, dtype=bool)
            reps = max(5, n_calls // 200)
            t0 = time.perf_counter()
            for _ in range(reps):
                _, state = ctrl.predict(obs_n, state, start)
                start = np.zeros(1024, dtype=bool)
            batch.append((time.perf_counter() - t0) / reps / 1024)
        key = name.replace("-", "").lower()
        t1, tn = np.median(one) * 1e6, np.median(batch) * 1e6
        RESULTS[f"{key}_predict_us"], RESULTS[f"{key}_predict_per_env_us_N1024"] = t1, tn
        target = "  (target ≤ 15 µs)" if name == "PPN-PI" else ""
        print(f"{name:7s} predict: {t1:7.1f} µs per call (1 env){target};  {tn:6.3f} µs per env (N = 1024)")
