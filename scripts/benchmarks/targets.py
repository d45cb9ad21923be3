"""Section 0. the speed targets side by side, the kernel's stages, memory per env (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.jit import max_threads
from quad_attitude_env.kernel import OUT
from quad_attitude_env.task import OBS_DIM
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

from .common import RESULTS, record

# ---- 0. speed targets ---------------------------------------------------------------------------------------------
CLOCK = time.thread_time
"""The single-env targets' clock: CPU time of this thread, so that on a shared machine the time spent waiting
for a core is not counted (a single env steps on the calling thread). The vector env's figures are wall clock:
its kernel runs on numba's worker threads, whose work this thread's CPU time would leave out."""


def _zero_env(n: int, **kwargs) -> QuadAttitudeVectorEnv:
    """``QuadAttitudeVectorEnv(n)`` stepped 300 times under zero actions: in the steady state of staggered
    episodes (zero actions crash in ~1-2 s, so several rows reset at every step)."""
    venv = QuadAttitudeVectorEnv(n, **kwargs)
    zeros = np.zeros((n, 3), dtype=np.float32)
    venv.reset(seed=0)
    for _ in range(300):
        venv.step(zeros)
    return venv


def _zero_rate(venv: QuadAttitudeVectorEnv, steps: int) -> float:
    """Wall-clock env-steps/s of ``venv.step`` under zero actions, autoresets inside the timed steps."""
    n = venv.num_envs
    zeros = np.zeros((n, 3), dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(zeros)
    return n * steps / (time.perf_counter() - t0)


def _kernel_rate(venv: QuadAttitudeVectorEnv, steps: int) -> float:
    """Wall-clock env-steps/s of the step kernel alone (``AttitudeTask.step_packed`` on all rows of a copy of
    ``venv``'s arrays, zero actions, no Python around it and no resets): the ceiling of the vector env."""
    n = venv.num_envs
    task, rows, act = venv.task, venv.task.rows(n), np.zeros((n, 3))
    arrays = venv._arrays.copy()
    arrays.k[:] = np.minimum(arrays.k, task.n_steps - steps)  # no episode reaches its time limit while timed
    out = np.empty((n, OUT.width))
    obs = np.empty((n, OBS_DIM), dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        task.step_packed(rows, arrays, act, out, obs)
    return n * steps / (time.perf_counter() - t0)


def _alternating(fn: Callable[[QuadAttitudeVectorEnv], float], envs: dict, repeats: int) -> dict:
    """Median of ``fn(env)`` per key over ``repeats`` rounds that alternate the envs (same background load)."""
    rates: dict = {key: [] for key in envs}
    for _ in range(repeats):
        for key, env in envs.items():
            rates[key].append(fn(env))
    return {key: float(np.median(v)) for key, v in rates.items()}


STAGES = ("models", "actuate", "integrate", "reference", "score", "measure", "emit")
"""The step kernel's stages in call order (:func:`quad_attitude_env.kernel.env_step`; ``models``: the
registered models' torque, ``reference``: the reference at the step's end)."""


def _stages_driver():
    """A numba driver that runs the first ``level + 1`` of :data:`STAGES` of every row, ``steps`` times, on one
    thread, summing every stage's outputs (so that none is dead code) and leaving the step count unchanged."""
    from quad_attitude_env import kernel as kern
    from quad_attitude_env.jit import njit
    from quad_attitude_env.models import composed_module
    from quad_attitude_env.references import reference_at

    torque, base, dt_at = composed_module().model_torque, kern.REFERENCE, kern.CONST.at.dt
    actuate, plant, geometry, integrate = kern.actuate, kern._plant, kern._geometry, kern.integrate
    score, measure, emit = kern.score, kern.measure, kern.emit

    def run(level, steps, x, z, prev, act, k, key, model, c, out, obs):
        acc = 0.0
        for _ in range(steps):
            for i in range(x.shape[0]):
                kk = k[i]
                td = torque(i, key, kk, z, model, c)
                acc += td[0] + td[1] + td[2]
                if level >= 1:
                    a, tc = actuate(i, z, act, kk, c)
                    pl, geo = plant(i, model), geometry(c)
                    acc += a[0] + tc[0]
                if level >= 2:
                    s, cmd, meas, take = integrate(i, x, z, kk, key, td, pl, geo, model, c)
                    acc += s[0] + s[4] + s[7] + cmd[0] + meas[0] + meas[3] + take
                if level >= 3:
                    t = (kk + 1) * c[dt_at]
                    ref, ref_rate = reference_at(i, model, base, t)
                    acc += ref[0] + ref[1] + ref[2] + ref_rate[0] + ref_rate[1] + ref_rate[2]
                if level >= 4:
                    p = (prev[i, 0], prev[i, 1], prev[i, 2])
                    s, euler, err, flags, rewards = score(s, a, p, t, ref, ref_rate, c)
                    acc += s[0] + euler[0] + err[0] + err[1] + err[2] + flags[3] + rewards[1] + rewards[3]
                if level >= 5:
                    measure(i, z, kk, key, s, euler, meas, take, model, c)
                if level >= 6:
                    emit(i, x, z, prev, k, out, obs, model, c, s, euler, ref, ref_rate, err, a, tc, cmd, td, flags,
                         rewards, pl, geo)  # fmt: skip
                    k[i] = kk
        return acc

    return njit(run, cache=False)


def _stage_costs(venv: QuadAttitudeVectorEnv, steps: int, repeats: int) -> dict[str, float]:
    """Nanoseconds per env-step of each of :data:`STAGES` on one thread (zero actions, ``venv``'s rows as
    they are, the same step repeated): the difference between running the first j + 1 stages and the first j,
    medians over ``repeats`` alternating rounds. Their sum falls short of the kernel's own time: the driver's
    action check and the step's advance are left out, and the repeated step finds its data in cache."""
    run = _stages_driver()
    n = venv.num_envs
    act, out = np.zeros((n, 3)), np.empty((n, OUT.width))
    obs = np.empty((n, OBS_DIM), dtype=np.float32)

    def timed(level: int, count: int) -> float:
        a = venv._arrays.copy()
        t0 = time.perf_counter()
        run(level, count, a.x, a.z, a.prev, act, a.k, a.key, a.model, venv.task.constants, out, obs)
        return (time.perf_counter() - t0) / (n * count) * 1e9

    for level in range(len(STAGES)):
        timed(level, 1)  # compiles on the first call
    totals = np.median([[timed(level, steps) for level in range(len(STAGES))] for _ in range(repeats)], axis=0)
    return dict(zip(STAGES, np.diff(totals, prepend=0.0)))


def _bytes_per_env(n: int) -> float:
    import tracemalloc

    tracemalloc.start()
    venv = QuadAttitudeVectorEnv(n)
    venv.reset(seed=0)
    zeros = np.zeros((n, 3), dtype=np.float32)
    for _ in range(3):
        venv.step(zeros)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del venv
    return peak / n


def targets(repeats: int, quick: bool) -> None:
    print("\n== 0. speed targets (default scenario, zero actions, autoresets counted) ==")
    _single_targets(repeats, 1000 if quick else 4000)
    steps = 300 if quick else 1000
    r1024 = _vector_targets(repeats, steps)
    _large_targets(repeats, steps, r1024)


def _single_targets(repeats: int, n: int) -> None:
    """The single env's step and reset ÷ Pendulum-v1's (this thread's CPU time, interleaved rounds)."""
    pend, quad = gym.make("Pendulum-v1"), gym.make("QuadAttitude-v0")
    zero_q, zero_p = np.zeros(3, dtype=np.float32), np.zeros(1, dtype=np.float32)

    def step_time(env, action) -> float:
        """CPU seconds per ``step``, timed per episode (the clock is read around each run of steps between
        resets, so its ~0.5 µs cost is spread over the episode and the resets are not timed)."""
        env.reset(seed=0)
        pc = CLOCK
        total, done = 0.0, 0
        while done < n:
            t0 = pc()
            while True:
                _, _, term, trunc, _ = env.step(action)
                done += 1
                if term or trunc or done == n:
                    break
            total += pc() - t0
            env.reset()
        return total / n

    def reset_time(env, seeded: bool) -> float:
        pc = CLOCK
        t0 = pc()
        for i in range(200):
            env.reset(seed=i) if seeded else env.reset()
        return (pc() - t0) / 200

    step_time(pend, zero_p), step_time(quad, zero_q)  # warm-up
    rows = []
    for _ in range(repeats):
        rows.append(
            (
                step_time(quad, zero_q) / step_time(pend, zero_p),
                reset_time(quad, True) / reset_time(pend, True),
                reset_time(quad, False) / reset_time(pend, False),
            )
        )
    step_r, reset_r, reset_u = np.median(np.array(rows), axis=0)
    record("target_single_step_ratio", step_r, f"single-env step ÷ Pendulum-v1 step          {step_r:6.2f}  (≤ 0.6)")
    record("target_single_reset_ratio", reset_r, f"single-env reset(seed=i) ÷ Pendulum-v1's    {reset_r:6.2f}  (≤ 1.0)")
    record(
        "target_single_reset_unseeded_ratio", reset_u, f"single-env reset() ÷ Pendulum-v1's (no seed) {reset_u:4.2f}"
    )


def _vector_targets(repeats: int, steps: int) -> float:
    """N = 1024 with zero actions: the env and the kernel alone, on all cores and one thread, and the kernel's
    stages. Returns the env's rate on all cores."""
    cores = max_threads()
    variants = {
        "all": _zero_env(1024),
        "all_nofp": _zero_env(1024, fingerprints=False),
        "one": _zero_env(1024, num_threads=1),
    }
    env_rate = _alternating(lambda v: _zero_rate(v, steps), variants, repeats)
    kernel_rate = _alternating(lambda v: _kernel_rate(v, steps), {k: variants[k] for k in ("all", "one")}, repeats)
    r1024 = env_rate["all"]
    record(
        "target_vector_N1024_zero",
        r1024,
        f"vector N=1024, zero actions, autoresets, {cores} threads: {r1024 / 1e6:6.3f} M env-steps/s  (≥ 1.5)",
    )
    record(
        "target_vector_N1024_zero_nofp",
        env_rate["all_nofp"],
        f"  same, fingerprints=False:                {env_rate['all_nofp'] / 1e6:6.3f} M env-steps/s",
    )
    record(
        "target_vector_N1024_zero_one_thread",
        env_rate["one"],
        f"  same, one thread:                        {env_rate['one'] / 1e6:6.3f} M env-steps/s",
    )
    record(
        "target_vector_N1024_kernel_only",
        kernel_rate["all"],
        f"  the step kernel alone (no resets, no Python), {cores} threads: {kernel_rate['all'] / 1e6:6.3f} M"
        " env-steps/s (the ceiling)",
    )
    record(
        "target_vector_N1024_kernel_one_thread",
        kernel_rate["one"],
        f"  the step kernel alone, one thread:       {kernel_rate['one'] / 1e6:6.3f} M env-steps/s",
    )
    speedup = kernel_rate["all"] / kernel_rate["one"]
    record("target_kernel_thread_speedup", speedup, f"kernel speed-up, {cores} threads ÷ one   {speedup:6.2f}  (≥ 1.8)")
    costs = _stage_costs(variants["one"], max(20, steps // 5), repeats)
    for stage, ns in costs.items():
        RESULTS[f"kernel_stage_{stage}_ns"] = float(ns)
    total = sum(costs.values())
    record(
        "kernel_stages_ns",
        total,
        "  the kernel's stages, one thread, ns per env-step: "
        + ", ".join(f"{stage} {ns:.0f}" for stage, ns in costs.items())
        + f"; sum {total:.0f} (the kernel alone: {1e9 / kernel_rate['one']:.0f})",
    )
    return r1024


def _large_targets(repeats: int, steps: int, r1024: float) -> None:
    """N = 16384: the per-env rate against N = 1024's, and the bytes per env."""
    big = _zero_env(16384)
    r16k = float(np.median([_zero_rate(big, max(20, steps // 16)) for _ in range(max(1, repeats // 2))]))
    del big
    ratio = r16k / r1024
    record(
        "target_vector_N16384_zero", r16k, f"vector N=16384, zero actions, autoresets: {r16k / 1e6:6.3f} M env-steps/s"
    )
    record("target_vector_N16384_ratio", ratio, f"per-env rate N=16384 ÷ N=1024             {ratio:6.2f}  (≥ 0.9)")
    b = _bytes_per_env(16384)
    record("target_bytes_per_env", b, f"memory per env at N=16384 (tracemalloc peak) {b:8,.0f} B  (≤ 4096)")
