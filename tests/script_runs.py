"""Test helper: run one of the project's scripts in a subprocess, the way a user does."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def run_script(script: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python scripts/<script> args...`` from the repository root, output captured as text."""
    command = [sys.executable, str(ROOT / "scripts" / script), *args]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def train_meta(out: Path, *args: str) -> dict[str, Any]:
    """Run ``scripts/train_ppo.py args... --out OUT`` to completion (raising on failure); its ``meta.json``."""
    proc = run_script("train_ppo.py", *args, "--out", str(out), timeout=300)
    proc.check_returncode()
    return json.loads((Path(out) / "meta.json").read_text())


def recipe_file(path: Path, base: str, **changes: Any) -> Path:
    """Write the recipe ``base`` (a shipped hyperparameter file's name) with ``changes`` to its keys as ``path``."""
    import yaml

    from agents.config import read_hyperparams

    recipe = {**read_hyperparams(base).raw, **changes}
    path.write_text(yaml.safe_dump({"QuadAttitude-v0": recipe}))
    return path
