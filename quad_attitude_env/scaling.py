"""Thread scaling of the vector env: env-steps per second at a few thread counts, measured side by side.

On a shared machine a lone timing says little; the rounds here alternate the thread counts (1, 2, 1, 2, ...)
so that every count sees the same background load, and the figures are medians over rounds. Two levels:

- ``kernel``: the kernel call alone (:meth:`~quad_attitude_env.task.AttitudeTask.step_packed` on all rows);
- ``env``: :meth:`QuadAttitudeVectorEnv.step` (kernel, autoresets, infos), under fixed random actions;
- ``cpu``: the kernel's env-steps per CPU-second of the process (all threads), which the load hardly moves.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .jit import check_threads
from .kernel import OUT
from .task import OBS_DIM
from .vector_env import QuadAttitudeVectorEnv


def thread_scaling(
    num_envs: int = 1024,
    threads: Sequence[int] = (1, 2),
    steps: int = 200,
    rounds: int = 5,
    scenario: str = "default",
) -> dict[str, Any]:
    """``{"num_envs", "steps", "rounds", "kernel": {threads: env-steps/s}, "env": {...}, "cpu": {...},
    "speedup": {level: last count over first}}`` (medians over ``rounds``; each round times ``steps`` control
    steps per count). ``cpu`` is the kernel's env-steps per second of the process's CPU time (all threads):
    equal across counts means the threads add no work, so the wall-clock speedup on idle cores is the
    count."""
    counts = [check_threads(t) for t in threads]
    envs = {t: QuadAttitudeVectorEnv(num_envs, scenario, num_threads=t, fingerprints=False) for t in counts}
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, num_envs, 3))
    rates: dict[str, dict[int, list[float]]] = {lv: {t: [] for t in counts} for lv in ("kernel", "env", "cpu")}
    out, obs = np.empty((num_envs, OUT.width)), np.empty((num_envs, OBS_DIM), dtype=np.float32)
    for env in envs.values():  # compile / warm up
        env.reset(seed=0)
        env.step(actions[0])
    for _ in range(rounds):
        for t, env in envs.items():
            env.reset(seed=0)
            task, arrays, rows = env.task, env._arrays, env.task.rows(num_envs)
            start, cpu = time.perf_counter(), time.process_time()
            for a in actions:
                task.step_packed(rows, arrays, a, out, obs)
            rates["kernel"][t].append(steps * num_envs / (time.perf_counter() - start))
            rates["cpu"][t].append(steps * num_envs / (time.process_time() - cpu))
            env.reset(seed=0)
            start = time.perf_counter()
            for a in actions:
                env.step(a)
            rates["env"][t].append(steps * num_envs / (time.perf_counter() - start))
    medians = {level: {t: float(np.median(v)) for t, v in r.items()} for level, r in rates.items()}
    speedup = {level: m[counts[-1]] / m[counts[0]] for level, m in medians.items()}
    return {"num_envs": num_envs, "steps": steps, "rounds": rounds, **medians, "speedup": speedup}


def main() -> None:
    """Print :func:`thread_scaling` at N = 1024 for 1 and 2 threads (``python -m quad_attitude_env.scaling``)."""
    r = thread_scaling()
    print(f"N = {r['num_envs']}, {r['steps']} steps x {r['rounds']} alternating rounds (median env-steps/s)")
    for level in ("kernel", "env", "cpu"):
        cells = ", ".join(f"{t} thread(s): {v / 1e6:.3f} M" for t, v in r[level].items())
        print(f"  {level:6s} {cells}; speedup {r['speedup'][level]:.2f}x")


if __name__ == "__main__":
    main()
