"""Section 6. evaluation, serial against vector (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

from .common import RESULTS


def _time_evaluate(policy, name: str, episodes: int, backend: str, repeats: int) -> float:
    """Fastest wall time [s] of ``repeats`` metrics-only evaluations of ``policy`` on ``default``."""
    from quad_attitude_env.evaluation import evaluate

    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        evaluate({name: policy}, "default", seeds=range(episodes), backend=backend, keep_trajectories=False)
        best = min(best, time.perf_counter() - start)
    return best


def evaluation(repeats: int, episodes: int, policies: tuple[str, ...] = ("pid", "ppo")) -> None:
    import torch

    from quad_attitude_env.env import QuadAttitudeEnv
    from quad_attitude_env.evaluation import evaluate
    from quad_attitude_env.evaluation.registry import make_policy

    torch.set_num_threads(1)
    print(f"\n== 6. evaluation: evaluate() serial vs vector on default, {episodes} episodes (metrics only) ==")
    print(f"{'policy':<10} {'episodes':>8} {'serial s':>9} {'vector s':>9} {'ratio':>7}")
    env = QuadAttitudeEnv("default")
    for name in policies:
        policy = make_policy(name, env)
        for backend in ("serial", "vector"):  # warm-up: compilation, first-call caches
            evaluate({name: policy}, "default", seeds=range(2), backend=backend, keep_trajectories=False)
        serial = _time_evaluate(policy, name, episodes, "serial", max(1, repeats // 3))
        vector = _time_evaluate(policy, name, episodes, "vector", repeats)
        RESULTS[f"evaluation_{name}_ratio"] = serial / vector
        print(f"{name:<10} {episodes:>8} {serial:>9.2f} {vector:>9.3f} {serial / vector:>6.1f}x", flush=True)
