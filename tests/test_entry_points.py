"""The console entry points (``[project.scripts]``) name the commands' ``main`` in ``agents.commands``, and each
``scripts/<name>.py`` of the checkout is a thin wrapper that calls that same ``main``."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "quad-attitude-evaluate": ("agents.commands.evaluate", "evaluate.py"),
    "quad-attitude-train": ("agents.commands.train", "train_ppo.py"),
    "quad-attitude-train-residual": ("agents.commands.train_residual", "train_residual.py"),
    "quad-attitude-tune": ("agents.commands.tune", "tune_controllers.py"),
    "quad-attitude-export": ("agents.commands.export", "export.py"),
}
"""Entry point -> (its module, the script that wraps it)."""


def entry_points() -> dict[str, str]:
    """``[project.scripts]`` of pyproject.toml: name -> ``module:function`` (read as text: tomllib is 3.11+)."""
    text = (ROOT / "pyproject.toml").read_text()
    section = re.search(r"^\[project\.scripts\]\n(.*?)(?=^\[)", text, re.S | re.M)
    assert section, "pyproject.toml has no [project.scripts]"
    return dict(re.findall(r'^([\w-]+)\s*=\s*"([\w.:]+)"', section.group(1), re.M))


def test_every_command_is_an_entry_point_to_its_main():
    assert entry_points() == {name: f"{module}:main" for name, (module, _) in COMMANDS.items()}
    for module, _ in COMMANDS.values():
        assert callable(importlib.import_module(module).main)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_script_only_calls_its_commands_main(name):
    module, script = COMMANDS[name]
    tree = ast.parse((ROOT / "scripts" / script).read_text())
    imports = [n for n in tree.body if isinstance(n, ast.ImportFrom) and n.module == module]
    assert imports and "main" in {a.name for a in imports[0].names}, f"scripts/{script} does not import {module}"
    defined = [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.ClassDef)]
    assert defined == [], f"scripts/{script} defines {[n.name for n in defined]}: that belongs in {module}"
