"""The light core: without the [train] extra's packages (torch, stable-baselines3, sb3-contrib, tensorboard, rliable
blocked at import in a subprocess) the package imports, evaluates classical and shipped learned policies (from their
npz weights), runs a suite and exports C; the commands that need an extra say which in one line, exit status 2.
:mod:`quad_attitude_env.extras` is the one check they share."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from quad_attitude_env.extras import EXTRAS, MissingExtra, missing_modules, require_extra

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ("torch", "stable_baselines3", "sb3_contrib", "tensorboard", "rliable")

BLOCKER = """\
import importlib.abc
import os
import sys

BLOCKED = set(os.environ["QA_BLOCKED"].split(","))


class Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)", name=name)
        return None


sys.meta_path.insert(0, Blocked())
"""


@pytest.fixture
def blocked(tmp_path):
    """Run ``python args...`` from the checkout with ``modules`` unimportable (a ``sitecustomize`` on PYTHONPATH
    installs a finder that raises ModuleNotFoundError for them), the checkout's packages first on the path."""
    boot = tmp_path / "boot"
    boot.mkdir()
    (boot / "sitecustomize.py").write_text(BLOCKER)

    def run(*args: str, modules=TRAIN, timeout: float = 120) -> subprocess.CompletedProcess:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(boot), str(ROOT)]), "QA_BLOCKED": ",".join(modules),
               "MPLBACKEND": "Agg", "TQDM_DISABLE": "1"}  # fmt: skip
        return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=timeout)  # fmt: skip

    return run


def script(name: str) -> str:
    return str(ROOT / "scripts" / name)


def test_the_blocker_blocks(blocked):
    run = blocked("-c", "import torch")
    assert run.returncode == 1 and "blocked by the test" in run.stderr


def test_imports_without_torch(blocked):
    code = textwrap.dedent("""
        import sys
        import gymnasium as gym
        import quad_attitude_env, controllers, agents, agents.policies, agents.commands.tune
        from agents import load_agent
        agent = load_agent("ppo")
        env = gym.make("QuadAttitude-v0")
        obs, _ = env.reset(seed=0)
        action, _ = agent.predict(obs[None], deterministic=True)
        heavy = sorted({"torch", "stable_baselines3", "sb3_contrib", "optuna"} & set(sys.modules))
        assert not heavy, heavy
        print(type(agent).__name__, action.shape)
    """)
    run = blocked("-c", code)
    assert run.returncode == 0, run.stderr
    assert "(1, 3)" in run.stdout


def test_evaluate_suite_and_c_export_without_torch(blocked, tmp_path):
    ev = blocked(script("evaluate.py"), "--policies", "pid", "ppo", "residual_pid", "--episodes", "2",
                 "--n-boot", "50", "--no-plots", "--out", str(tmp_path / "eval"))  # fmt: skip
    assert ev.returncode == 0, ev.stderr
    assert (tmp_path / "eval" / "summary.json").exists() and "residual_pid" in ev.stdout
    suite = blocked(script("evaluate.py"), "--policies", "pid", "ppo", "--suite", "robustness", "--episodes", "1",
                    "--n-boot", "20", "--no-plots", "--quiet", "--out", str(tmp_path / "suite"))  # fmt: skip
    assert suite.returncode == 0, suite.stderr
    assert (tmp_path / "suite" / "robustness.json").exists()
    export = blocked(script("export.py"), "--policy", "ppo", "--format", "c", "--out", str(tmp_path / "c"))
    assert export.returncode == 0, export.stderr
    assert (tmp_path / "c" / "ppo.c").exists() and (tmp_path / "c" / "ppo.h").exists()


def _one_line(run: subprocess.CompletedProcess, prog: str, what: str, extra: str) -> None:
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr
    assert lines[0].startswith(f"{prog}: {what} needs the [{extra}] extra: pip install 'quad-attitude[{extra}]'")
    assert "(missing: " in lines[0] and "Traceback" not in run.stderr


@pytest.mark.parametrize("name", ["train_ppo.py", "train_residual.py"])
def test_training_names_its_extra(blocked, tmp_path, name):
    run = blocked(script(name), "--timesteps", "512", "--out", str(tmp_path / "run"))
    _one_line(run, name, "training", "train")
    assert "torch" in run.stderr and not (tmp_path / "run").exists()
    assert blocked(script(name), "--help").returncode == 0  # the options are readable without the extra


def test_tuning_and_study_name_their_extra(blocked, tmp_path):
    tune = blocked(script("tune_controllers.py"), "--out", str(tmp_path / "tune"), modules=("optuna", "cmaes"))
    _one_line(tune, "tune_controllers.py", "tuning", "tune")
    assert not (tmp_path / "tune").exists()
    study = blocked("-m", "quad_attitude_env.evaluation.study", str(tmp_path))
    _one_line(study, "study.py", "a training-seed study's report", "train")


def test_a_zip_model_names_its_extra(blocked, tmp_path):
    """A saved SB3 model without plain weights beside it (a copy of the shipped one, renamed)."""
    src = ROOT / "agents" / "pretrained"
    for suffix in (".zip", "_vecnormalize.pkl", ".json"):
        (tmp_path / f"mine{suffix}").write_bytes((src / f"ppo_default{suffix}").read_bytes())
    model = str(tmp_path / "mine.zip")
    ev = blocked(script("evaluate.py"), "--policies", model, "--episodes", "1", "--out", str(tmp_path / "eval"))
    _one_line(ev, "evaluate.py", f"loading the SB3 model {model}", "train")
    export = blocked(script("export.py"), "--policy", model, "--format", "c", "--out", str(tmp_path / "c"))
    _one_line(export, "export.py", f"loading the SB3 model {model}", "train")
    onnx = blocked(script("export.py"), "--policy", "ppo", "--format", "onnx", "--out", str(tmp_path / "o"),
                   modules=("onnx", "onnxruntime"))  # fmt: skip
    _one_line(onnx, "export.py", "ONNX export", "export")
    assert not any((tmp_path / d).exists() for d in ("eval", "c", "o"))


def test_require_extra_is_one_line(capsys, monkeypatch):
    assert missing_modules(["json", "no_such_module_qa", "no_such_parent_qa.child"]) == [
        "no_such_module_qa", "no_such_parent_qa.child"]  # fmt: skip
    require_extra("train", "nothing", ["json"])  # present: no error
    with pytest.raises(MissingExtra) as info:
        require_extra("tune", "tuning", ["json", "no_such_module_qa"])
    assert str(info.value) == (
        "tuning needs the [tune] extra: pip install 'quad-attitude[tune]' (missing: no_such_module_qa)"
    )
    assert info.value.extra == "tune" and info.value.missing == ("no_such_module_qa",)
    assert isinstance(info.value, ModuleNotFoundError)
    monkeypatch.setattr(sys, "argv", ["/some/where/quad-attitude-train"])
    with pytest.raises(SystemExit) as exit_:
        require_extra("train", "training", ["no_such_module_qa"], command=True)
    assert exit_.value.code == 2
    assert capsys.readouterr().err == (
        "quad-attitude-train: training needs the [train] extra: pip install 'quad-attitude[train]' "
        "(missing: no_such_module_qa)\n"
    )


def test_extras_match_pyproject():
    """Every module :data:`EXTRAS` checks is installed by that extra of pyproject.toml (by distribution name)."""
    text = (ROOT / "pyproject.toml").read_text()
    distribution = {"stable_baselines3": "stable-baselines3", "sb3_contrib": "sb3-contrib"}
    core = text[text.index("dependencies = [") : text.index("]\n", text.index("dependencies = ["))]
    for extra, modules in EXTRAS.items():
        start = text.index(f"\n{extra} = [")
        block = text[start : text.index("]\n", start)]
        for module in modules:
            name = distribution.get(module, module)
            assert f'"{name}' in block, f"[{extra}] does not install {name}"
            assert f'"{name}' not in core, f"{name} is in the core and in [{extra}]"
    for heavy in ("torch", "stable-baselines3", "sb3-contrib", "tensorboard", "optuna", "rliable", "pandas"):
        assert f'"{heavy}' not in core, f"{heavy} in the core dependencies"
