"""The layer rules and the single episode loop, checked on the source (``quad_attitude_env.layers``)."""

from __future__ import annotations

import ast
from pathlib import Path

from quad_attitude_env import layers as imports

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


def test_the_rules_catch_every_upward_import_lazy_ones_included(tmp_path):
    files = {
        "quad_attitude_env/__init__.py": "",
        "quad_attitude_env/env.py": "def f():\n    import controllers\n",  # lazy, still wrong-way
        "quad_attitude_env/evaluation/__init__.py": "",
        "quad_attitude_env/evaluation/registry.py": "def g():\n    import agents\n",  # the registry too, lazily
        "quad_attitude_env/evaluation/run.py": "def g():\n    from controllers import pid\n",
        "controllers/__init__.py": "",
        "controllers/pid.py": "from ..quad_attitude_env import env\n",  # relative, allowed (core)
        "controllers/tuning.py": "def h():\n    from agents import policy\n",  # controllers never reach agents
        "agents/__init__.py": "import importlib\nimportlib.import_module('quad_attitude_env.evaluation.run')\n",
        "agents/policy.py": "from controllers import pid\n",  # allowed: agents sit on controllers
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    _, edges = imports.import_graph(tmp_path)
    found = sorted({v.split(":")[0] for v in imports.violations(edges)})
    assert found == ["agents", "controllers.tuning", "quad_attitude_env.env", "quad_attitude_env.evaluation.registry",
                     "quad_attitude_env.evaluation.run"]  # fmt: skip


def test_the_evaluation_imports_no_policy_package_and_finds_them_by_entry_point():
    _, edges = imports.import_graph(ROOT)
    up = [e for e in edges if imports.layer(e.source) in ("core", "evaluation")
          and imports.layer(e.target) in ("controllers", "agents")]  # fmt: skip
    assert up == []
    down = [e for e in edges if imports.layer(e.source) == "controllers" and imports.layer(e.target) == "agents"]
    assert down == []
    from importlib.metadata import entry_points

    from quad_attitude_env.providers import GROUP

    assert {ep.value for ep in entry_points(group=GROUP)} >= {"controllers.policies:PROVIDER",
                                                              "agents.policies:PROVIDER"}  # fmt: skip


def test_the_old_checker_path_is_the_same_module():
    from quad_attitude_env.evaluation import imports as old

    assert old is imports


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


def test_make_policy_resolves_both_kinds_after_a_bare_import_of_the_evaluation():
    import subprocess
    import sys

    code = (
        "import sys, quad_attitude_env.evaluation as E\n"
        "assert not any(m.split('.')[0] in ('controllers', 'agents') for m in sys.modules)\n"
        "print(type(E.make_policy('pid')).__name__, type(E.make_policy('ppo')).__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    assert out == ["CascadePID", "LearnedAgent"]


LAW_CLASSES = ("CascadePID", "PPNPICascade", "PIDParams", "PPNPIParams")
LAW_MODULES = {"controllers/pid.py", "controllers/ppn_pi.py"}


def test_no_module_dispatches_on_a_law_type_outside_its_own():
    """Consumers ask the law registry (``controllers.laws``), they do not test for a law's class."""
    found = []
    for pkg in imports.PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel in LAW_MODULES:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Call) and getattr(node.func, "id", None) in ("isinstance", "issubclass"):
                    names = {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)}
                    names |= {n.attr for n in ast.walk(node.args[1]) if isinstance(n, ast.Attribute)}
                    if names & set(LAW_CLASSES):
                        found.append(f"{rel}:{node.lineno}")
    assert found == []
