"""The evaluation section of the benchmark: ``evaluate`` serial vs vector, side by side in one run.

    python scripts/benchmark_evaluation.py              # pid and ppo, 100 episodes each
    python scripts/benchmark_evaluation.py --episodes 20

For each policy, the wall time of ``evaluate({name: policy}, "default", seeds=range(K), backend=...,
keep_trajectories=False)`` (metrics only, as a sweep runs it) with the policy object built once beforehand,
serial (one episode at a time on the single env) and vector (all K seeds as one batch on the vector env); the
ratio is serial ÷ vector. One warm-up run of each backend comes first (numba compilation, caches); the timed
serial run is repeated ``--repeats`` times and the vector run ``3 ×`` as often, and the fastest round of each is
kept (the machine may be shared). Everything runs on one thread (torch threads = 1).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from quad_attitude_env.env import QuadAttitudeEnv
from quad_attitude_env.evaluation import evaluate
from quad_attitude_env.evaluation.registry import make_policy

POLICIES = ("pid", "ppo")
"""The policies of the section: the cascade PID (a classical controller) and the shipped PPO agent."""


def time_evaluate(policy: Any, name: str, episodes: int, backend: str, repeats: int) -> float:
    """Fastest wall time [s] of ``repeats`` metrics-only evaluations of ``policy`` on ``default``."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        evaluate({name: policy}, "default", seeds=range(episodes), backend=backend, keep_trajectories=False)
        best = min(best, time.perf_counter() - start)
    return best


def evaluation_section(episodes: int = 100, repeats: int = 1, policies: tuple[str, ...] = POLICIES) -> list[dict]:
    """Print the table ``policy | episodes | serial s | vector s | ratio`` and return its rows."""
    import torch

    torch.set_num_threads(1)
    print(f"\n== evaluation: evaluate() serial vs vector on default, {episodes} episodes (metrics only) ==")
    print(f"{'policy':<10} {'episodes':>8} {'serial s':>9} {'vector s':>9} {'ratio':>7}")
    rows = []
    env = QuadAttitudeEnv("default")
    for name in policies:
        policy = make_policy(name, env)
        for backend in ("serial", "vector"):  # warm-up: compilation, first-call caches
            evaluate({name: policy}, "default", seeds=range(2), backend=backend, keep_trajectories=False)
        serial = time_evaluate(policy, name, episodes, "serial", repeats)
        vector = time_evaluate(policy, name, episodes, "vector", 3 * repeats)
        row = {"policy": name, "episodes": episodes, "serial_s": serial, "vector_s": vector, "ratio": serial / vector}
        print(f"{name:<10} {episodes:>8} {serial:>9.2f} {vector:>9.3f} {serial / vector:>6.1f}x", flush=True)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="episodes per policy (default 100)")
    parser.add_argument("--repeats", type=int, default=1, help="timed serial rounds (vector: 3x as many)")
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), help="policy names (default pid ppo)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.repeats < 1:
        parser.error("--episodes and --repeats must be >= 1")
    evaluation_section(args.episodes, args.repeats, tuple(args.policies))


if __name__ == "__main__":
    main()
