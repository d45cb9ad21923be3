"""The layer rules and the single episode loop, checked on the source (``quad_attitude_env.evaluation.imports``)."""

from __future__ import annotations

import ast
from pathlib import Path

from quad_attitude_env.evaluation import imports

ROOT = Path(__file__).resolve().parents[1]


def test_no_import_breaks_the_layer_rules():
    _, edges = imports.import_graph(ROOT)
    assert imports.violations(edges) == []


def test_no_import_cycle_crosses_a_layer():
    modules, edges = imports.import_graph(ROOT)
    crossing = [c for c in imports.cycles(modules, edges) if len({imports.layer(m) for m in c}) > 1]
    assert crossing == []


def test_no_import_cycle_at_all():
    modules, edges = imports.import_graph(ROOT)
    assert imports.cycles(modules, edges) == []


def test_from_package_import_submodule_is_an_edge_to_the_submodule(tmp_path):
    files = {
        "quad_attitude_env/__init__.py": "from .env import X\n",
        "quad_attitude_env/env.py": "from . import task\n",  # the submodule, not the package's __init__
        "quad_attitude_env/task.py": "from . import X, env\n",  # X is the package's own name: both edges
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    _, edges = imports.import_graph(tmp_path)
    assert {(e.source, e.target) for e in edges} == {
        ("quad_attitude_env", "quad_attitude_env.env"),
        ("quad_attitude_env.env", "quad_attitude_env.task"),
        ("quad_attitude_env.task", "quad_attitude_env"),
        ("quad_attitude_env.task", "quad_attitude_env.env"),
    }


def test_the_rules_catch_wrong_way_and_eager_registry_imports(tmp_path):
    files = {
        "quad_attitude_env/__init__.py": "",
        "quad_attitude_env/env.py": "def f():\n    import controllers\n",  # lazy, still wrong-way
        "quad_attitude_env/evaluation/__init__.py": "",
        "quad_attitude_env/evaluation/registry.py": "import agents\n",  # the registry, but eager
        "quad_attitude_env/evaluation/run.py": "def g():\n    from controllers import pid\n",  # not the registry
        "controllers/__init__.py": "",
        "controllers/pid.py": "from ..quad_attitude_env import env\n",  # relative, allowed (core)
        "agents/__init__.py": "import importlib\nimportlib.import_module('quad_attitude_env.evaluation.run')\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    _, edges = imports.import_graph(tmp_path)
    found = sorted({v.split(":")[0] for v in imports.violations(edges)})
    assert found == ["agents", "quad_attitude_env.env", "quad_attitude_env.evaluation.registry",
                     "quad_attitude_env.evaluation.run"]  # fmt: skip


def test_the_installed_commands_are_the_scripts_layer(tmp_path):
    files = {
        "quad_attitude_env/__init__.py": "",
        "quad_attitude_env/evaluation/__init__.py": "",
        "quad_attitude_env/evaluation/run.py": "",
        "agents/__init__.py": "",
        "agents/policy.py": "from .commands import evaluate\n",  # agents must not import its commands
        "agents/commands/__init__.py": "",
        "agents/commands/evaluate.py": "from quad_attitude_env.evaluation import run\nfrom agents import policy\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    _, edges = imports.import_graph(tmp_path)
    assert imports.layer("agents.commands.evaluate") == "scripts" and imports.layer("agents.commander") == "agents"
    assert [v.split(":")[0] for v in imports.violations(edges)] == ["agents.policy"]


LOOP_OWNER = "quad_attitude_env/rollout.py"
"""The one module whose functions step an env with a policy's ``predict`` in a loop."""
NOT_YET_ON_THE_LOOP: set[str] = set()
"""Modules allowed their own episode loop for now (none: the tuner rolls out through ``rollout_batch``)."""
TRAINING_COLLECTORS = {"agents/imitation.py": ["imitate"]}
"""Training-data collectors, SB3's ``collect_rollouts`` kind: DAgger steps the run's own wrapped, normalized
training VecEnv (autoreset, ``VecNormalize`` statistics), which is not an evaluation episode."""


def _episode_loops(path: Path) -> list[str]:
    """Functions of ``path`` with a loop that calls both ``.predict(`` and ``.step(``."""
    tree = ast.parse(path.read_text())
    found = []
    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef):
            continue
        for loop in (n for n in ast.walk(fn) if isinstance(n, ast.For | ast.While)):
            called = {
                c.func.attr for c in ast.walk(loop) if isinstance(c, ast.Call) and isinstance(c.func, ast.Attribute)
            }
            if {"predict", "step"} <= called:
                found.append(fn.name)
                break
    return found


def test_one_episode_loop():
    owners = {}
    for pkg in imports.PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            loops = _episode_loops(path)
            if loops and rel not in NOT_YET_ON_THE_LOOP:
                owners[rel] = loops
    assert owners == {LOOP_OWNER: ["rollout", "rollout_batch"], **TRAINING_COLLECTORS}


def test_import_graph_command_runs(capsys):
    assert imports.main([str(ROOT)]) == 0
    out = capsys.readouterr().out
    assert "# layer violations: 0" in out and "[evaluation] quad_attitude_env.evaluation.registry ->" in out
