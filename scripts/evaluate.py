#!/usr/bin/env python
"""Evaluate policies on identical seeds (``python scripts/evaluate.py --help``): the command
``quad-attitude-evaluate``, whose options and logic are in :mod:`agents.commands.evaluate`."""

from __future__ import annotations

import sys

from agents.commands.evaluate import DESCRIPTION, EvaluateArgs, configuration, main  # noqa: F401  (re-exported)

if __name__ == "__main__":
    sys.exit(main())
