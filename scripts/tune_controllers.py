#!/usr/bin/env python
"""Tune the cascade PID or PPN-PI (``python scripts/tune_controllers.py --help``): the command
``quad-attitude-tune``, whose options and logic are in :mod:`agents.commands.tune`."""

from __future__ import annotations

import sys

from agents.commands.tune import main

if __name__ == "__main__":
    sys.exit(main())
