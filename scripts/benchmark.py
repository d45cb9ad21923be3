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
import sys

import gymnasium as gym
import numpy as np

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.provenance import atomic_write
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the sections' package beside this file

from benchmarks.common import RESULTS  # noqa: E402
from benchmarks.controllers import controllers  # noqa: E402
from benchmarks.evaluation import evaluation  # noqa: E402
from benchmarks.margins import margins  # noqa: E402
from benchmarks.peers import PEER_BUILDERS, peer_worker, peers  # noqa: E402
from benchmarks.ppo import ppo  # noqa: E402
from benchmarks.single import single_env  # noqa: E402
from benchmarks.startup import startup  # noqa: E402
from benchmarks.targets import targets  # noqa: E402
from benchmarks.training import training  # noqa: E402
from benchmarks.vector import vector_env  # noqa: E402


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
