"""What every section shares: the PD policy, the results and the step timer."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

PD_GAINS = np.array([4.0, 4.0, 2.0], dtype=np.float32)
PD_DAMP = np.float32(0.3)
RESULTS: dict[str, float] = {}


def pd_policy(obs: np.ndarray) -> np.ndarray:
    """A crude PD law on the observation (angle error, measured rates): flies full 10 s episodes."""
    return np.clip(PD_GAINS * obs[..., 12:15] - PD_DAMP * obs[..., 3:6], -1.0, 1.0).astype(np.float32)


def record(key: str, value: float, text: str) -> None:
    RESULTS[key] = float(value)
    print(text, flush=True)


def timed_steps(env, policy: Callable, n: int, seed: int = 0) -> float:
    """Mean seconds per ``env.step`` call over ``n`` steps (resets and the policy not timed)."""
    pc = time.perf_counter
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(n):
        a = policy(obs)
        t0 = pc()
        obs, _, term, trunc, _ = env.step(a)
        total += pc() - t0
        if term or trunc:
            obs, _ = env.reset()
    return total / n
