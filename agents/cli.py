"""Command line shared by ``scripts/train_ppo.py`` and ``scripts/train_residual.py``."""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from .training import VEC_BACKENDS, TrainConfig, train


def parse_args(argv: list[str] | None, default_hyperparams: str, default_out: str) -> TrainConfig:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--hyperparams", default=default_hyperparams,
                   help="rl-zoo3 hyperparameter file (path, or name in agents/hyperparams/)")
    p.add_argument("--scenario", default="default")
    p.add_argument("--timesteps", type=int, default=None, help="total env steps (default: the file's n_timesteps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=default_out)
    p.add_argument("--resume", action="store_true", help="continue from the run's newest checkpoint")
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--vec", choices=VEC_BACKENDS, default=TrainConfig.vec)
    p.add_argument("--checkpoint-freq", type=int, default=TrainConfig.checkpoint_freq)
    p.add_argument("--eval-freq", type=int, default=TrainConfig.eval_freq, help="learning-curve interval (0: off)")
    p.add_argument("--eval-episodes", type=int, default=TrainConfig.eval_episodes)
    p.add_argument("--env-kwargs", type=json.loads, default={},
                   help='extra env keyword arguments as JSON, e.g. \'{"episode_seconds": 1}\'')
    p.add_argument("--torch-threads", type=int, default=TrainConfig.torch_threads)
    p.add_argument("--ship", default=None, help="copy the result to agents/pretrained/<SHIP>.* with an eval summary")
    p.add_argument("--ship-scenarios", nargs="*", default=[], help="also evaluate these scenarios for --ship")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    a = p.parse_args(argv)
    command = shlex.join(["python", sys.argv[0], *(sys.argv[1:] if argv is None else argv)])
    return TrainConfig(
        hyperparams=a.hyperparams, scenario=a.scenario, timesteps=a.timesteps, seed=a.seed, out=a.out,
        resume=a.resume, n_envs=a.n_envs, vec=a.vec, checkpoint_freq=a.checkpoint_freq, eval_freq=a.eval_freq,
        eval_episodes=a.eval_episodes, env_overrides=a.env_kwargs, progress=not a.no_progress,
        torch_threads=a.torch_threads, ship=a.ship, ship_scenarios=a.ship_scenarios, command=command, verbose=a.verbose,
    )


def main(argv: list[str] | None = None, default_hyperparams: str = "ppo", default_out: str = "runs/ppo") -> None:
    cfg = parse_args(argv, default_hyperparams, default_out)
    path = train(cfg)
    print(f"saved {path}")
