"""Speed benchmark of quad-attitude, printed from one run on one machine (medians of repeated runs).

    python scripts/benchmark.py            # full run (a few minutes)
    python scripts/benchmark.py --quick    # short run (~1 min)
    python scripts/benchmark.py --peers --skip targets single vector controllers ppo startup evaluation training

Sections:

0. the speed targets, side by side (``default``, zero actions, autoresets counted): single-env ``step`` and
   ``reset(seed=...)`` ÷ Pendulum-v1's (same wrappers from ``gym.make``, interleaved rounds, this thread's CPU
   time); ``QuadAttitudeVectorEnv(1024)`` wall-clock env-steps/s with zero actions on all cores and on one
   thread, every ``step`` call timed including the autoresets it performs (the headline), the step kernel alone
   (its ceiling) on all cores and on one thread, alternating rounds, and their ratio; the cost of each of the
   kernel's stages on one thread (ns per env-step, :func:`_stage_costs`); the per-env rate at
   N = 16384 ÷ that of N = 1024; bytes per env (``tracemalloc`` peak of building, resetting and stepping
   N = 16384, ÷ N).
1. single env: ``gym.make("QuadAttitude-v0").step`` time ÷ ``gym.make("Pendulum-v1").step`` time, timed per
   ``step`` call (resets and the policy excluded), interleaved rounds; the quad flies a PD law on its observation
   (full-length episodes), Pendulum takes random actions. Also reset cost and the numpy backend.
2. vector env: env-steps/s of ``QuadAttitudeVectorEnv`` at N = 1, 64, 1024, 4096 (PD actions; timed ``step``
   calls) and of ``gymnasium.vector.SyncVectorEnv`` over the single env, and their ratio; the cost of one
   autoreset, and a reset-heavy run with random actions (episodes of ~35 steps) at N = 1024.
3. controllers: ``PPNPICascade``/``CascadePID`` ``predict`` µs per call (1 env) and per env (N = 1024).
4. PPO (SB3, default ``MlpPolicy``, small ``n_steps``) training steps/s with ``DummyVecEnv`` of 8 single envs vs
   the native adapter ``QuadAttitudeSB3VecEnv(8)`` (and 64), torch on one thread.
5. start-up: import + first step in a fresh interpreter, with the numba cache warm and cold.
6. evaluation: wall time of ``evaluate({name: policy}, "default", seeds=range(K), backend=...,
   keep_trajectories=False)`` (metrics only, as a sweep runs it; the policy built once), serial (one episode at a
   time on the single env) vs vector (all K seeds as one batch on the vector env), for the PID and the shipped
   PPO, K = 100 (quick: 20); one warm-up run of each backend first, the fastest of the rounds kept, ratio =
   serial ÷ vector.
7. training: env-steps/s of a hyperparameter file's run as ``scripts/train_ppo.py`` builds it (its wrappers,
   VecNormalize, native vector env; learning-curve evaluations and checkpoints excluded), for the from-scratch
   recipe ``fast`` and the earlier shipped recipe ``ppo_imitation``, split into rollout collection and the
   gradient update (the time inside ``model.train``), in CPU seconds of this process.
8. peers (``--peers``, needs the optional extra ``[peers]``; one line says it is skipped otherwise): control steps/s
   and physics substeps/s at N = 1024 of this env (``default``, zero actions, autoresets), L2F's C++ simulator
   through its Python bindings (its vector API: step, observe, reward, termination, resets) and Crazyflow (JAX;
   attitude control at 500 Hz, Euler and RK4), interleaved rounds, wall clock; each one's integrator, substeps per
   control step and the cores it used (process CPU time ÷ wall time) are printed beside it. The peers use every
   core; RK4 substeps/s per core puts the integrators on one footing.

9. margins: wall time of each built-in policy's linear margins at hover (``evaluate(..., margins=True)``'s work:
   trim, Jacobians, three broken loops, disk margins) and their sum, fastest of 3 rounds (quick: 1).

Sections 1-7 run on one core (torch threads = 1, the vector env on one thread); section 0's vector figures and
the peers use every core. The machine may be shared: medians of ``--repeats`` rounds are reported (with the best
round where load matters), and ratios are taken within a round. Section 0's single-env ratios count this
thread's CPU time (``time.thread_time``), everything else wall-clock time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import NamedTuple

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.jit import max_threads
from quad_attitude_env.kernel import OUT
from quad_attitude_env.provenance import atomic_write
from quad_attitude_env.task import OBS_DIM
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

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
    pend, quad = gym.make("Pendulum-v1"), gym.make("QuadAttitude-v0")
    zero_q, zero_p = np.zeros(3, dtype=np.float32), np.zeros(1, dtype=np.float32)
    n = 1000 if quick else 4000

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
    steps = 300 if quick else 1000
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
    del variants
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
    rand_rate = np.median(
        [vector_rate(venv, n, 30 if quick else 100, lambda o: randoms[next(it) % 16]) for _ in range(repeats)]
    )
    record(
        "vector_N1024_random_actions",
        rand_rate,
        f"N=1024 random actions (episodes ~35 steps, reset-bound, measured): {rand_rate:,.0f} env-steps/s",
    )
    venv_nofp = QuadAttitudeVectorEnv(n, num_threads=1, fingerprints=False)
    rand_nofp = np.median(
        [vector_rate(venv_nofp, n, 30 if quick else 100, lambda o: randoms[next(it) % 16]) for _ in range(repeats)]
    )
    record(
        "vector_N1024_random_actions_nofp",
        rand_nofp,
        f"N=1024 random actions, fingerprints=False (measured): {rand_nofp:,.0f} env-steps/s",
    )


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


# ---- 4. PPO --------------------------------------------------------------------------------------------------------
def ppo(repeats: int, total: int) -> None:
    print(f"\n== 4. PPO training steps/s (SB3 PPO, MlpPolicy, n_steps=128, batch 256, {total} steps, 1 thread) ==")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv

    torch.set_num_threads(1)

    def learn_rate(make_venv, n_envs: int) -> tuple[float, float]:
        venv = make_venv(n_envs)
        venv.seed(0)
        model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=4, seed=0, device="cpu", verbose=0)
        t0 = time.perf_counter()
        model.learn(total)
        learn = model.num_timesteps / (time.perf_counter() - t0)  # whole rollouts: may exceed ``total``
        # rollout collection alone (policy forward + env), the part the env can speed up
        obs = venv.reset()
        t0 = time.perf_counter()
        steps = 0
        while steps < total // 2:
            with torch.no_grad():
                actions, _, _ = model.policy(torch.as_tensor(obs))
            obs, _, _, _ = venv.step(np.clip(actions.numpy(), -1, 1))
            steps += n_envs
        collect = steps / (time.perf_counter() - t0)
        venv.close()
        return learn, collect

    makers = {
        "DummyVecEnv(8)": (lambda n: DummyVecEnv([lambda: gym.make("QuadAttitude-v0") for _ in range(n)]), 8),
        "native adapter(8)": (lambda n: QuadAttitudeSB3VecEnv(n), 8),
        "native adapter(64)": (lambda n: QuadAttitudeSB3VecEnv(n), 64),
    }
    base = None
    for name, (make, n) in makers.items():
        runs = [learn_rate(make, n) for _ in range(repeats)]
        learn, collect = float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))
        key = name.replace(" ", "_").replace("(", "_").replace(")", "")
        RESULTS[f"ppo_learn_{key}"], RESULTS[f"ppo_collect_{key}"] = learn, collect
        base = base or learn
        print(
            f"{name:20s} learn {learn:8,.0f} steps/s ({learn / base:4.2f}× DummyVecEnv)   "
            f"rollout collection only {collect:9,.0f} steps/s",
            flush=True,
        )


# ---- 5. start-up ---------------------------------------------------------------------------------------------------
def startup() -> None:
    print("\n== 5. start-up: fresh interpreter, import + make + reset + first step ==")
    code = (
        "import time; t=time.perf_counter(); import gymnasium as gym, numpy as np, quad_attitude_env; "
        "e=gym.make('QuadAttitude-v0'); e.reset(seed=0); e.step(np.zeros(3)); "
        "from quad_attitude_env.vector_env import QuadAttitudeVectorEnv; v=QuadAttitudeVectorEnv(4); v.reset(seed=0); "
        "v.step(np.zeros((4, 3))); print(time.perf_counter()-t)"
    )
    warm = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = float(
            subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
        )
    env = {**os.environ, "QUAD_ATTITUDE_BACKEND": "numpy"}
    numpy_only = float(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    )
    record("startup_warm_s", warm, f"numba cache warm: {warm:5.2f} s")
    record("startup_cold_s", cold, f"numba cache cold (compiles the kernels): {cold:5.2f} s")
    record("startup_numpy_s", numpy_only, f"numpy backend (no numba import): {numpy_only:5.2f} s")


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


# ---- 8. peers ----------------------------------------------------------------------------------------------------
PEER_ENVS = 1024
PEER_MODULES = ("l2f", "crazyflow")
"""The optional extra ``[peers]``: L2F's C++ simulator (its Python bindings) and Crazyflow (JAX)."""


class Peer(NamedTuple):
    name: str
    integrator: str
    substeps: int
    """Physics integration steps per control step."""
    step: str
    """What one timed control step does."""
    run: Callable[[int], None]
    """Run ``k`` control steps of all ``PEER_ENVS`` envs and wait until they are done."""


def _self_peer(n: int) -> Peer:
    venv = QuadAttitudeVectorEnv(n)
    zeros = np.zeros((n, 3), dtype=np.float32)
    venv.reset(seed=0)
    for _ in range(300):  # into the steady state of staggered episodes (zero actions crash in ~1-2 s)
        venv.step(zeros)

    def run(k: int) -> None:
        for _ in range(k):
            venv.step(zeros)

    sc = venv.scenario
    threads = venv.task.num_threads
    return Peer(
        f"this env ({sc.name}, {threads} thread{'s' if threads != 1 else ''})",
        "RK4",
        int(sc.substeps),
        f"{1 / sc.dt:g} Hz control, {int(sc.substeps)} RK4 substeps (h = {1e3 * sc.physics_dt:g} ms), rotor lag, "
        "latency, noise, reward, termination, observation, autoresets; zero actions",
        run,
    )


def _l2f_peer(n: int) -> Peer:
    """L2F's vector API (its loops are OpenMP ``parallel for``; ``OMP_NUM_THREADS`` sets the threads)."""
    import l2f

    vec = l2f.vector_selector[n]
    device, rng = l2f.Device(), vec.VectorRng()
    envs, params = vec.VectorEnvironment(), vec.VectorParameters()
    states, next_states = vec.VectorState(), vec.VectorState()
    vec.initialize_rng(device, rng, 0)
    vec.initialize_environment(device, envs)
    vec.sample_initial_parameters(device, envs, params, rng)
    vec.sample_initial_state(device, envs, params, states, rng)
    obs = np.empty((n, envs.OBSERVATION_DIM), dtype=np.float32)
    rewards, dones = np.empty(n, dtype=np.float32), np.empty(n, dtype=bool)
    actions = np.zeros((n, envs.ACTION_DIM), dtype=np.float32)
    limit, episode = envs.EPISODE_STEP_LIMIT, np.zeros(n, dtype=np.int64)

    def run(k: int) -> None:  # what its SB3 VecEnv does per step, less the per-env info dicts
        for _ in range(k):
            vec.step(device, envs, params, states, actions, next_states, rng)
            vec.observe(device, envs, params, next_states, obs, rng)
            vec.reward(device, envs, params, states, actions, next_states, rewards, rng)
            vec.terminated(device, envs, params, states, dones, rng)
            episode[:] += 1
            done = dones | (episode >= limit)
            episode[done] = 0
            vec.sample_initial_parameters_if_truncated(device, envs, params, done, rng)
            vec.sample_initial_state_if_truncated(device, envs, params, next_states, done, rng)
            vec.observe(device, envs, params, next_states, obs, rng)
            states.assign(next_states)

    one, one_params = l2f.Environment(), l2f.Parameters()
    l2f.initialize_environment(device, one)
    l2f.initial_parameters(device, one, one_params)
    h = json.loads(l2f.parameters_to_json(device, one, one_params))["integration"]["dt"]
    run(50)
    threads = os.environ.get("OMP_NUM_THREADS", "all")
    return Peer(
        f"L2F (C++, OpenMP {threads} thread{'' if threads == '1' else 's'})",
        "RK4",
        1,
        f"{1 / h:g} Hz control, 1 RK4 step (h = {1e3 * h:g} ms), motor lag, observation noise, reward, termination, "
        "autoresets (its SB3 VecEnv's calls, less the info dicts); zero actions",
        run,
    )


def _crazyflow_peer(n: int, integrator: str) -> Peer:
    import jax
    import jax.numpy as jnp
    from crazyflow.sim import Sim

    sim = Sim(n_worlds=n, n_drones=1, control="attitude", integrator=integrator, freq=500, attitude_freq=500)
    sim.reset()
    cmd = np.zeros((n, 1, 4), dtype=np.float32)
    cmd[..., 3] = 1.01 * float(np.asarray(sim.data.params.mass).reshape(-1)[0]) * 9.81  # [roll, pitch, yaw, thrust N]
    cmd = jnp.asarray(cmd)
    substeps = sim.freq // sim.control_freq

    def run(k: int) -> None:
        for _ in range(k):
            sim.attitude_control(cmd)
            sim.step(substeps)
        jax.block_until_ready(sim.data)

    run(20)  # compile
    return Peer(
        f"Crazyflow (JAX, {integrator})",
        "RK4" if integrator == "rk4" else integrator.capitalize(),
        int(substeps),
        f"{sim.control_freq} Hz attitude control, {substeps} {integrator} step (h = {1e3 / sim.freq:g} ms), "
        "first-principles dynamics, no resets; hover command",
        run,
    )


PEER_BUILDERS: dict[str, Callable[[int], Peer]] = {
    "self": _self_peer,
    "l2f": _l2f_peer,
    "l2f_1thread": _l2f_peer,
    "crazyflow_euler": lambda n: _crazyflow_peer(n, "euler"),
    "crazyflow_rk4": lambda n: _crazyflow_peer(n, "rk4"),
}
PEER_ENV = {"l2f_1thread": {"OMP_NUM_THREADS": "1"}}
"""Environment variables of a peer's worker beyond ``SCIPY_ARRAY_API=1`` (L2F on one OpenMP thread: its OpenMP
barriers degrade badly when the machine has fewer free cores than threads)."""


PEER_REPLY = "peer-reply:"
"""Prefix of a peer worker's protocol lines on its stdout."""


def peer_worker(key: str) -> None:
    """Serve one peer in this process: print its description as one JSON line, then for each line ``k`` read
    from stdin run ``k`` control steps and print ``wall_s cpu_s`` (this process's clocks)."""
    peer = PEER_BUILDERS[key](PEER_ENVS)
    meta = {"name": peer.name, "integrator": peer.integrator, "substeps": peer.substeps, "step": peer.step}
    print(PEER_REPLY, json.dumps(meta), flush=True)
    for line in sys.stdin:
        t0, c0 = time.perf_counter(), time.process_time()
        peer.run(int(line))
        print(PEER_REPLY, time.perf_counter() - t0, time.process_time() - c0, flush=True)


def _reply(worker: subprocess.Popen) -> str:
    """The next protocol line of a peer worker (a peer library may print to stdout too)."""
    for line in worker.stdout:
        if line.startswith(PEER_REPLY):
            return line[len(PEER_REPLY) :].strip()
    raise RuntimeError(f"peer worker {worker.args[-1]} exited (code {worker.wait()}) before replying")


def peers(repeats: int, quick: bool) -> None:
    """Each simulator in its own worker process (Crazyflow needs ``SCIPY_ARRAY_API=1`` before scipy is first
    imported; JAX's and numba's thread pools stay apart); the workers take turns, one at a time."""
    import importlib.util

    print(f"\n== 8. peers: this env, L2F and Crazyflow side by side (N = {PEER_ENVS}, interleaved rounds) ==")
    missing = [m for m in PEER_MODULES if importlib.util.find_spec(m) is None]
    if len(missing) == len(PEER_MODULES):
        print("skipped: the optional extra [peers] is not installed (pip install -e '.[peers]': l2f, crazyflow)")
        return
    for m in missing:
        print(f"{m}: skipped, not installed (pip install -e '.[peers]')")
    keys = ["self"] + [k for k in PEER_BUILDERS if k != "self" and k.split("_")[0] not in missing]
    env = {**os.environ, "SCIPY_ARRAY_API": "1"}
    workers = {
        k: subprocess.Popen(
            [sys.executable, __file__, "--peer-worker", k],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env={**env, **PEER_ENV.get(k, {})},
        )  # fmt: skip
        for k in keys
    }
    try:
        info = {k: json.loads(_reply(w)) for k, w in workers.items()}
        steps = 100 if quick else 300
        wall, cpu = {k: [] for k in keys}, {k: [] for k in keys}
        for _ in range(repeats):
            for k, w in workers.items():
                w.stdin.write(f"{steps}\n")
                w.stdin.flush()
                t, c = map(float, _reply(w).split())
                wall[k].append(t)
                cpu[k].append(c)
    finally:
        for w in workers.values():
            w.stdin.close()
            w.wait(timeout=60)
    print(f"{os.cpu_count()} CPUs; wall-clock rates, medians of {repeats} rounds of {steps} control steps; "
          "cores = process CPU time / wall time")  # fmt: skip
    print(f"{'simulator':34s} {'control steps/s':>16s} {'substeps/s':>12s} {'integrator':>10s} {'substeps':>8s} "
          f"{'cores':>5s} {'RK4 substeps/s per core':>24s}")  # fmt: skip
    for k in keys:
        p = info[k]
        w, c = float(np.median(wall[k])), float(np.median(cpu[k]))
        rate, cores = PEER_ENVS * steps / w, c / w
        sub = rate * p["substeps"]
        per_core = f"{sub / max(cores, 1e-9) / 1e6:21.2f} M" if p["integrator"] == "RK4" else f"{'-':>23s}"
        RESULTS[f"peers_{k}_control_steps_per_s"] = rate
        RESULTS[f"peers_{k}_substeps_per_s"] = sub
        RESULTS[f"peers_{k}_cores"] = cores
        print(f"{p['name']:34s} {rate / 1e6:14.3f} M {sub / 1e6:10.3f} M {p['integrator']:>10s} {p['substeps']:8d} "
              f"{cores:5.2f} {per_core}", flush=True)  # fmt: skip
    for k in keys:
        print(f"  {info[k]['name']}: {info[k]['step']}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short run (fewer repeats and steps)")
    parser.add_argument("--repeats", type=int, default=None, help="rounds per measurement (default 7, quick 3)")
    parser.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    parser.add_argument(
        "--skip",
        nargs="*",
        default=[],
        choices=["targets", "single", "vector", "controllers", "ppo", "startup", "evaluation", "training", "margins"],
    )
    parser.add_argument(
        "--peers",
        action="store_true",
        help="also time L2F and Crazyflow beside this env (section 8; needs the optional extra [peers])",
    )
    parser.add_argument("--peer-worker", choices=sorted(PEER_BUILDERS), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.peer_worker:
        peer_worker(args.peer_worker)
        return
    repeats = args.repeats or (3 if args.quick else 7)
    import numba

    versions = f"python {sys.version.split()[0]}  numpy {np.__version__}  gymnasium {gym.__version__}"
    print(f"quad-attitude benchmark  {versions}  numba {numba.__version__}")
    backend = QuadAttitudeVectorEnv(1).task.backend
    print(f"backend {backend}, {os.cpu_count()} CPUs, repeats {repeats}")
    if "targets" not in args.skip:
        targets(repeats, args.quick)
    if "single" not in args.skip:
        single_env(repeats, 1500 if args.quick else 5000)
    if "vector" not in args.skip:
        vector_env(repeats, [1, 64, 1024, 4096], 1024 if args.quick else 4096, args.quick)
    if "controllers" not in args.skip:
        controllers(repeats, 1000 if args.quick else 5000)
    if "ppo" not in args.skip:
        ppo(1 if args.quick else 3, 4096 if args.quick else 16384)
    if "startup" not in args.skip:
        startup()
    if "evaluation" not in args.skip:
        evaluation(repeats, 20 if args.quick else 100)
    if "training" not in args.skip:
        training(1 if args.quick else 3, 3 if args.quick else 10)
    if args.peers:
        peers(repeats, args.quick)
    if "margins" not in args.skip:
        margins(1 if args.quick else 3)
    if args.json:
        atomic_write(args.json, json.dumps(RESULTS, indent=2))
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
