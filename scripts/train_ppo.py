#!/usr/bin/env python
"""Train PPO on QuadAttitude-v0 (logic in :mod:`agents.training`).

    python scripts/train_ppo.py --scenario default --timesteps 1000000 --seed 0 --out runs/ppo
    python scripts/train_ppo.py --out runs/ppo --resume          # continue a killed run
    python scripts/train_ppo.py ... --ship ppo_default           # also write agents/pretrained/ppo_default.*
"""

from agents.cli import main

if __name__ == "__main__":
    main(default_hyperparams="ppo", default_out="runs/ppo")
