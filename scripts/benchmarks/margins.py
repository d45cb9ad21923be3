"""Section 9. the built-ins' linear margins (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

from .common import RESULTS


def margins(repeats: int) -> None:
    """Section 9: wall time of the linear margins (``linear_margins_of``: trim, Jacobians, three loops, disk
    margins) of each built-in policy and of all of them together, every core, fastest of ``repeats`` rounds."""
    from quad_attitude_env.env import QuadAttitudeEnv
    from quad_attitude_env.evaluation import available_policies, make_policy
    from quad_attitude_env.evaluation.margins import linear_margins_of

    print("\n== 9. margins: linear margins at hover per policy (s, fastest round) ==")
    env = QuadAttitudeEnv("default")
    objects = {n: make_policy(n, env) for n in available_policies()}
    linear_margins_of(dict(list(objects.items())[:1]), env)  # warm-up: python-control, scipy, numba
    total = 0.0
    for name, policy in objects.items():
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            linear_margins_of({name: policy}, env)
            best = min(best, time.perf_counter() - start)
        RESULTS[f"margins_{name}_s"] = best
        total += best
        print(f"{name:<16} {best:>6.2f}", flush=True)
    RESULTS["margins_all_s"] = total
    print(f"{'all ' + str(len(objects)):<16} {total:>6.2f}", flush=True)
