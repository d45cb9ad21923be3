"""One command-line style: every flag with help, default and choices; mistakes end in one line, before any work."""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from quad_attitude_env.cli import build_parser, option, parse

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ("evaluate.py", "train_ppo.py", "train_residual.py")


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


@dataclass
class _Args:
    count: int = option(3, "how many")
    mode: str = option("a", "which mode", choices=("a", "b"))
    names: list[str] = option(["x"], "some names")
    fast: bool = option(False, "go fast")
    slow: bool = option(True, "skip the slow part")
    extra: dict = option({}, "JSON", flag="--extra-json")


def test_dataclass_to_parser():
    args = parse(_Args, ["--count", "5", "--mode", "b", "--names", "p", "q", "--fast", "--no-slow",
                         "--extra-json", '{"k": 1}'], "d")  # fmt: skip
    assert (args.count, args.mode, args.names, args.fast, args.slow, args.extra) == (5, "b", ["p", "q"], True, False,
                                                                                      {"k": 1})  # fmt: skip
    assert parse(_Args, [], "d") == _Args()
    text = build_parser(_Args, "d").format_help()
    assert "how many (default: 3)" in text and "{a,b}" in text and "--no-slow" in text


def test_mistakes_are_one_line(capsys):
    for argv in (["--mode", "c"], ["--count", "x"], ["--extra-json", "[1]"]):
        with pytest.raises(SystemExit) as exc:
            parse(_Args, argv, "d", prog="p")
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("p: error: ")

    def check(a):
        raise ValueError("--count is wrong")

    with pytest.raises(SystemExit):
        parse(_Args, [], "d", prog="p", checks=[check])
    assert capsys.readouterr().err == "p: error: --count is wrong\n"


def _parser_of(script: str) -> argparse.ArgumentParser:
    if script == "evaluate.py":
        spec = importlib.util.spec_from_file_location("evaluate_script", ROOT / "scripts" / script)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # dataclasses resolve annotations through the module
        spec.loader.exec_module(mod)
        return build_parser(mod.EvaluateArgs, mod.DESCRIPTION)
    from agents.cli import ResidualTrainConfig
    from agents.config import TrainConfig

    return build_parser(ResidualTrainConfig if script == "train_residual.py" else TrainConfig, "d")


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_flag_has_help(script):
    parser = _parser_of(script)
    flags = [a for a in parser._actions if a.option_strings and a.dest != "help"]
    assert len(flags) >= 14
    assert [a.dest for a in flags if not a.help] == []


def test_each_script_has_its_own_description_and_residual_flags():
    helps = {s: _run(s, "--help").stdout for s in SCRIPTS}
    descriptions = {s: h.split("options:")[0].split("\n\n", 1)[1].strip() for s, h in helps.items()}
    assert len(set(descriptions.values())) == 3
    from controllers.laws import residual_bases

    bases = "{" + ",".join(residual_bases()) + "}"  # every registered law a residual may sit on
    assert f"--base {bases}" in helps["train_residual.py"] and "--base-preset" in helps["train_residual.py"]
    assert "--base" not in helps["train_ppo.py"]
    assert "--scenario {default,hard,seed,seed_ideal,train}" in helps["evaluate.py"]


def _one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    return proc.stderr


def test_unknown_policy_lists_every_builtin_with_a_suggestion(tmp_path):
    err = _one_line_error(_run("evaluate.py", "--policies", "pidd", "--out", str(tmp_path / "o")))
    assert "Did you mean 'pid'?" in err
    for name in ("ppn_pi", "ppn_pi_tuned", "pid", "ppo", "residual", "residual_pid", "zero"):
        assert name in err


def test_scripts_check_names_and_out_before_any_work(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("")
    assert "--out" in _one_line_error(_run("evaluate.py", "--policies", "pid", "--out", str(blocked / "x")))
    assert "invalid choice" in _one_line_error(_run("evaluate.py", "--scenario", "nope"))
    assert "'robustness'" in _one_line_error(_run("evaluate.py", "--suite", "robust"))
    assert "--out" in _one_line_error(_run("evaluate.py", "--suite", "robustness", "--out", str(blocked / "x")))
    assert "'stress'" in _one_line_error(_run("evaluate.py", "--suite", "stres"))
    assert "--stress-k" in _one_line_error(_run("evaluate.py", "--suite", "stress", "--stress-k", "0"))
    err = _one_line_error(_run("train_ppo.py", "--hyperparams", "nope", "--out", str(tmp_path / "r")))
    assert "ppo, ppo_finetune, ppo_imitation, ppo_integral, recurrent_ppo, residual" in err
    assert "--out" in _one_line_error(_run("train_ppo.py", "--out", str(blocked / "x")))
    err = _one_line_error(_run("train_residual.py", "--base", "pid", "--base-preset", "paper", "--out", str(tmp_path)))
    assert "available: hand, margins, nominal, tuned" in err
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())
