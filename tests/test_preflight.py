"""A training-seed study checks, before its first seed trains, that what its report imports at the end imports
(``quad_attitude_env.evaluation.preflight``): a broken dependency ends it with one line naming the package."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from quad_attitude_env.evaluation import preflight


def _package(root: Path, name: str, source: str) -> None:
    (root / name).mkdir()
    (root / name / "__init__.py").write_text(source)


def test_a_dependency_broken_at_import_is_named_with_the_package_it_breaks(tmp_path, monkeypatch):
    """The rliable → arch → pandas 3 kind: the imported package's dependency raises a TypeError at import."""
    _package(tmp_path, "reportlib", "import reportdep\n")
    _package(tmp_path, "reportdep", "def deprecate(a, b):\n    pass\n\n\ndeprecate(1)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(preflight.StudyImportError) as exc:
        preflight.check_study_imports(("json", "reportlib"))
    message = str(exc.value)
    assert "\n" not in message
    assert message.startswith("the study's report needs reportlib (through reportdep), and `import reportlib` fails")
    assert "TypeError: deprecate() missing 1 required positional argument: 'b'" in message


def test_a_missing_package_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "rliable.library", None)  # what an uninstalled package gives
    with pytest.raises(preflight.StudyImportError, match=r"needs rliable, and `import rliable.library` fails"):
        preflight.check_study_imports()


def test_the_default_list_imports_here():
    preflight.check_study_imports()


def test_a_study_with_a_broken_report_dependency_fails_before_its_first_seed(tmp_path, monkeypatch, capsys):
    import agents.cli
    import agents.study
    from agents.commands import train

    started = []
    monkeypatch.setattr(agents.study, "train_seeds", lambda *a, **k: started.append(a))
    monkeypatch.setattr(agents.cli, "train", lambda *a, **k: started.append(a))
    for module in ("rliable.library", "rliable.metrics"):  # rliable installed, its report modules broken
        monkeypatch.setitem(sys.modules, module, None)
    out = tmp_path / "study"
    monkeypatch.setattr(sys, "argv", ["train_ppo.py", "--hyperparams", "fast", "--seeds", "0-1", "--out", str(out)])
    with pytest.raises(SystemExit) as exit_:
        train.main()
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1, err
    assert err.startswith("train_ppo.py: error: the study's report needs rliable, and `import rliable.library` fails")
    assert started == [] and not out.exists()
