#!/usr/bin/env python
"""Train a residual agent on a classical base (``python scripts/train_residual.py --help``): the command
``quad-attitude-train-residual``, whose options and logic are in :mod:`agents.commands.train_residual`."""

from __future__ import annotations

from agents.commands.train_residual import main

if __name__ == "__main__":
    main()
