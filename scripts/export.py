#!/usr/bin/env python
"""Export policies as C99, ONNX or plain weights (``python scripts/export.py --help``): the command
``quad-attitude-export``, whose options and logic are in :mod:`agents.commands.export`."""

from __future__ import annotations

import sys

from agents.commands.export import main

if __name__ == "__main__":
    sys.exit(main())
