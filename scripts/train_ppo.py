#!/usr/bin/env python
"""Train PPO on QuadAttitude-v0 (logic in :mod:`agents.training`). Examples::

python scripts/train_ppo.py --scenario default --timesteps 1000000 --seed 0 --out runs/ppo
python scripts/train_ppo.py --out runs/ppo --resume          # continue a killed run
python scripts/train_ppo.py ... --ship ppo_default           # also write agents/pretrained/ppo_default.*
python scripts/train_ppo.py --hyperparams fast --seeds 0-4 --out runs/fast   # a training-seed study
"""

from __future__ import annotations

import sys
from pathlib import Path

from agents.cli import main
from agents.config import TrainConfig
from quad_attitude_env.cli import fail
from quad_attitude_env.evaluation.outputs import OutputInUse, claim

DESCRIPTION = """\
Train a PPO agent on QuadAttitude-v0 with the hyperparameters of an rl-zoo3 file (agents/hyperparams/). Writes
OUT/model.zip, vecnormalize.pkl, meta.json (provenance), checkpoints/ (resumable with --resume),
learning_curve.csv (deterministic RMSE on seeds 10000+) and TensorBoard logs; with --ship also the model, its
evaluation against the classical baselines and its learning curve in agents/pretrained/.
"""


def ship_after_training(cfg: TrainConfig, model: Path) -> None:
    """With ``--ship``: copy the run into ``agents/pretrained/`` with its evaluation (the evaluation layer)."""
    if cfg.ship:
        from quad_attitude_env.evaluation.shipping import ship

        print(f"shipped {ship(model.parent, cfg.ship, scenarios=tuple(cfg.ship_scenarios))}")


def study_after_training(cfg: TrainConfig, runs: list[Path]) -> None:
    """With ``--seeds``: ``OUT/study.json``/``study.md``/learning curves; with ``--ship`` also the selected seed."""
    from quad_attitude_env.evaluation.study import write_study

    study = write_study(cfg.out, runs)
    print(Path(cfg.out, "study.md").read_text())
    if cfg.ship:
        from quad_attitude_env.evaluation.shipping import ship

        run = Path(study["runs"][f"seed_{study['selected_seed']}"]["dir"])
        print(f"shipped {ship(run, cfg.ship, scenarios=tuple(cfg.ship_scenarios))} (seed {study['selected_seed']})")


def run(description: str, prog: str, **defaults) -> None:
    """A training script's entry point: :func:`agents.cli.main` with the shipping and study steps and the ``--out``
    lock; a held ``--out`` ends the script with one line."""
    try:
        main(
            sys.argv[1:],
            description,
            prog,
            after=ship_after_training,
            after_study=study_after_training,
            hold=claim,
            **defaults,
        )
    except OutputInUse as exc:
        fail(str(exc), prog)


if __name__ == "__main__":
    run(DESCRIPTION, "train_ppo.py", hyperparams="ppo", out="runs/ppo")
