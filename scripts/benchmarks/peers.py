"""Section 8. peers: L2F and Crazyflow beside this env (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

from .common import RESULTS

SCRIPT = str(Path(__file__).resolve().parents[1] / "benchmark.py")
"""The benchmark script, which a peer's worker process runs with ``--peer-worker``."""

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
            [sys.executable, SCRIPT, "--peer-worker", k],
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
