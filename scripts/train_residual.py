#!/usr/bin/env python
"""Train a residual PPO agent on top of a classical controller (logic in :mod:`agents.training`; the base
controller and β are in the hyperparameter file's ``env_wrapper`` entry).

    python scripts/train_residual.py --scenario default --timesteps 300000 --seed 0 --out runs/residual
    python scripts/train_residual.py --out runs/residual --resume
"""

from agents.cli import main

if __name__ == "__main__":
    main(default_hyperparams="residual", default_out="runs/residual")
