#!/usr/bin/env python
"""Train PPO on QuadAttitude-v0 (``python scripts/train_ppo.py --help``): the command ``quad-attitude-train``, whose
options and logic are in :mod:`agents.commands.train`."""

from __future__ import annotations

from agents.commands.train import main

if __name__ == "__main__":
    main()
