"""The README and the docs site are checked like code.

- ``mkdocs build --strict`` passes (broken links, anchors, missing images and docstring warnings fail it);
- the built site shows no raw Sphinx role (``:class:``, ``:func:``, ...): the docstrings keep them, and
  ``docs/hooks/sphinx_roles.py`` renders them as code, linked where the target is on an API page;
- the README stays short, keeps its two commands, and nothing shown points at issues or notes a reader cannot see;
- every fenced block names its language, so no snippet or command escapes the checks below;
- every command shown uses the venv's interpreter (``.venv/bin/python``, ``.venv/bin/mkdocs``), in bash blocks
  and in code spans; every home, tutorial, how-to and reference page opens with a line saying what it is for
  (and, where it has commands, that they run after ``bash scripts/setup.sh``);
- every ```python block of README.md and docs/**/*.md runs as written, in a fresh namespace inside a temporary
  directory; a block is skipped only if its first line is ``# not run: <reason>``, a reason the reader sees too;
- every ```bash block runs, as one bash script inside a temporary workspace, with each command rewritten to a
  small size by :func:`small` (fewer episodes, trials and steps; the same script, seeds and other flags).
  Blocks that train, tune, run a suite or benchmark are marked ``slow``; a command :func:`small` cannot map fails
  the test, so a new command in the docs cannot go unrun;
- every file in ``docs/figures/`` is copied there by a documented command.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
FENCE = re.compile(r"^(?P<indent>[ ]*)```(?P<lang>[^\n`]*)\n(?P<body>.*?)^(?P=indent)```[ ]*$", re.M | re.S)
README_COMMANDS = (
    "bash scripts/setup.sh && .venv/bin/python scripts/evaluate.py",
    "bash scripts/setup.sh && .venv/bin/python -m pytest",
)
SKIP_MARK = "# not run:"
# Commands another check runs, each with where: the CI script runs setup and the test command itself, the docs
# build has its own test below, and a server does not end.
ELSEWHERE = {
    "bash scripts/setup.sh": ".ci/run",
    ".venv/bin/python -m pytest": ".ci/run",
    ".venv/bin/python -m pytest -m slow": "pytest -m slow",
    ".venv/bin/mkdocs build --strict": "test_mkdocs_build_is_strict",
    ".venv/bin/mkdocs serve": "test_mkdocs_build_is_strict (serve builds the same site)",
}
SLOW_WORDS = (
    "train_ppo.py",
    "train_residual.py",
    "tune_controllers.py",
    "--suite",
    "benchmark.py",
    "fuzz.py",
    "rl_zoo3",
    "--verify",
    "--measure",
    "--ship",
    "--policy all",
    "--margins",
    "delay_tradeoff.py",
)


def blocks(lang: str | None = None) -> list[tuple[str, str, str]]:
    """``(page:line, language, body)`` of every fenced block of the README and the docs pages."""
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in FENCE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            body = "\n".join(x[len(m["indent"]) :] for x in m["body"].splitlines())
            if lang is None or m["lang"].strip() == lang:
                out.append((f"{page.relative_to(ROOT)}:{line}", m["lang"].strip(), body))
    return out


def test_every_fenced_block_names_its_language():
    unnamed = [where for where, lang, _ in blocks() if not lang]
    assert not unnamed, f"fenced blocks without a language (python, bash, text, c): {unnamed}"


BARE_INTERPRETER = re.compile(r"(?<![\w/.-])(?:python3?|mkdocs)(?= )(?! -c\b)")


def test_every_command_uses_the_venv_interpreter():
    """One form in every command shown: ``.venv/bin/python scripts/...``, ``.venv/bin/python -m ...``,
    ``.venv/bin/mkdocs ...``, which work with or without the venv activated (a bare ``python`` is another
    interpreter, or none); in the bash blocks and in the code spans of the text."""
    bare = []
    for where, _, body in blocks("bash"):
        for command in commands(body):
            if BARE_INTERPRETER.search(command):
                bare.append(f"{where}: {command}")
    spans = re.compile(r"`([^`]+)`")
    for page in PAGES:
        text = FENCE.sub("", page.read_text())
        for span in spans.findall(text):
            if re.match(r"(?:python3?|mkdocs) (?!-c\b)", span.strip()):
                bare.append(f"{page.relative_to(ROOT)}: `{span}`")
    assert not bare, "commands without .venv/bin/:\n" + "\n".join(bare)


GUIDED = ("index.md", "tutorials", "how-to", "reference")


def test_every_page_says_what_it_is_for():
    """Every page of the home, tutorials, how-to guides and reference opens (after its title) with one italic
    line saying what it is for; a page with commands or snippets says they run after ``bash scripts/setup.sh``."""
    missing = []
    for page in sorted(DOCS.rglob("*.md")):
        rel = page.relative_to(DOCS)
        if rel.parts[0] not in GUIDED:
            continue
        text = page.read_text()
        paragraphs = text.split("\n\n")
        opening = paragraphs[1].strip() if len(paragraphs) > 1 else ""
        if not (opening.startswith("*") and opening.endswith("*")):
            missing.append(f"{rel}: no opening line saying what it is for")
            continue
        if re.search(r"^ *```(?:bash|python)", text, re.M) and "bash scripts/setup.sh" not in opening:
            missing.append(f"{rel}: has commands, but its opening line does not say they run after setup")
    assert not missing, "\n".join(missing)


def test_readme_is_short_and_keeps_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for command in README_COMMANDS:
        assert command in readme
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest" in ci and "bash scripts/setup.sh" in ci


def test_nothing_shown_points_at_issues_or_notes():
    """README, docs, the citation file, and the strings the package prints or writes (column descriptions,
    docstrings rendered into the API pages, script output)."""
    words = re.compile(r"\bissues?\b|\bnotes?\b|\bissue[- ]?#?\d+", re.I)
    found = []
    for page in [*PAGES, ROOT / "CITATION.cff"]:
        for i, line in enumerate(page.read_text().splitlines(), 1):
            if words.search(line):
                found.append(f"{page.relative_to(ROOT)}:{i}: {line.strip()}")
    numbered = re.compile(r"\bissues?[- ]?#?\d+|\bin the issues\b|\bclosing note", re.I)
    for folder in ("quad_attitude_env", "controllers", "agents", "scripts"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if numbered.search(line):
                    found.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not found, "\n".join(found)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """The docs site, built once for the tests that read it: the build's process and the site's directory."""
    out = tmp_path_factory.mktemp("site") / "site"
    mkdocs = Path(sys.executable).with_name("mkdocs")
    proc = subprocess.run(
        [str(mkdocs), "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    return proc, out


def test_mkdocs_build_is_strict(site):
    proc, out = site
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (out / "reference" / "api" / "controllers" / "index.html").exists()


SPHINX_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|obj|exc|const|type|ref|term|doc)(?::|&#58;)")


def test_site_shows_no_sphinx_roles(site):
    """The docstrings' roles reach the API pages as code (linked where their target is shown), never raw."""
    proc, out = site
    assert proc.returncode == 0, proc.stderr[-4000:]
    shown = [*out.rglob("*.html"), out / "search" / "search_index.json"]
    found = {str(p.relative_to(out)): len(SPHINX_ROLE.findall(p.read_text())) for p in shown}
    found = {page: n for page, n in found.items() if n}
    assert not found, f"raw Sphinx roles in the built site: {found}"


def test_every_figure_is_made_by_a_documented_command():
    copies = set()
    for _, _, body in blocks("bash"):
        for command in commands(body):
            words = shlex.split(command)
            if words and words[0] == "cp" and len(words) == 3 and words[2].startswith("docs/figures/"):
                dest = words[2]
                copies.add(Path(words[1]).name if dest.endswith("/") else Path(dest).name)
    figures = sorted(p.name for p in (DOCS / "figures").iterdir())
    assert figures and not set(figures) - copies, f"figures no documented command makes: {set(figures) - copies}"
    readme = (ROOT / "README.md").read_text()
    for target in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", readme):
        assert (ROOT / target).exists(), target


# ---- python snippets ---------------------------------------------------------------------------------------------


PYTHON = blocks("python")


@pytest.mark.parametrize("where,body", [(w, b) for w, _, b in PYTHON], ids=[w for w, _, _ in PYTHON])
def test_python_snippet_runs(where, body, tmp_path, monkeypatch):
    first = body.lstrip().splitlines()[0] if body.strip() else ""
    if first.startswith(SKIP_MARK):
        reason = first[len(SKIP_MARK) :].strip()
        assert reason, f"{where}: a skipped snippet must say why"
        pytest.skip(reason)
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    # dont_inherit: the snippet runs as written, without this file's `from __future__ import annotations`
    exec(compile(body, where, "exec", dont_inherit=True), {"__name__": "__snippet__"})  # noqa: S102


# ---- shell commands ----------------------------------------------------------------------------------------------


def commands(body: str) -> list[str]:
    """The commands of a bash block: continuation lines joined, comments and blank lines dropped."""
    text = re.sub(r"\\\n\s*", " ", body)
    out = []
    for line in text.splitlines():
        line = re.sub(r"(^|\s)#.*$", "", line).strip()
        if line:
            out.append(line)
    return out


def _set(words: list[str], flag: str, *values: str) -> list[str]:
    """``words`` with ``flag`` set to ``values`` (replacing its old values, or appended)."""
    if flag in words:
        i = words.index(flag)
        j = i + 1
        while j < len(words) and not words[j].startswith("--"):
            j += 1
        return [*words[:i], flag, *values, *words[j:]]
    return [*words, flag, *values]


def _drop(words: list[str], flag: str) -> list[str]:
    if flag not in words:
        return words
    i = words.index(flag)
    j = i + 1
    while j < len(words) and not words[j].startswith("--"):
        j += 1
    return [*words[:i], *words[j:]]


TRAIN_SMALL = [
    ("--timesteps", "512"),
    ("--n-envs", "2"),
    ("--env-kwargs", '{"episode_seconds": 1}'),
    ("--eval-freq", "256"),
    ("--eval-episodes", "1"),
    ("--checkpoint-freq", "256"),
    ("--max-wall-s", "30"),
]


def _file_has_mix(words: list[str]) -> bool:
    """Whether the training command's ``--hyperparams`` file names a training mixture (its ``mix`` key)."""
    if "--hyperparams" not in words:
        return False
    from agents.config import read_hyperparams

    return "mix" in read_hyperparams(words[words.index("--hyperparams") + 1]).raw


def small(command: str, variables: dict[str, str]) -> str | None:
    """The command at a small size, as a shell line; ``None`` for a command another check runs (:data:`ELSEWHERE`).

    Raises ``ValueError`` for a command it does not know, so every command shown is either run here or elsewhere.
    """
    for name, value in variables.items():
        command = command.replace(f'"${name}"', shlex.quote(value)).replace(f"${name}", shlex.quote(value))
    parts = [p.strip() for p in command.split("&&")]
    out = []
    for part in parts:
        if part in ELSEWHERE:
            continue
        words = shlex.split(part)
        if words[0] == "cp":
            out.append(shlex.join(words))
            continue
        if words[0] != ".venv/bin/python":
            raise ValueError(f"no small-size rule for: {part}")
        words = [sys.executable, *words[1:]]
        target = words[2] if words[1] == "-m" else words[1]
        if target.startswith("scripts/"):
            words[1] = str(ROOT / target)
        script = Path(target).name
        if script == "evaluate.py":
            words = _set(words, "--episodes", "2" if "--suite" not in words else "1")
            if "stress" in words:
                words = _set(words, "--stress-k", "2")
            words = _set(words, "--n-boot", "50")
        elif script in ("train_ppo.py", "train_residual.py"):
            mix = "--mix" in words or _file_has_mix(words)
            for flag, value in TRAIN_SMALL:
                if mix and flag in ("--n-envs", "--env-kwargs"):
                    continue  # a mixture needs its envs, and its blocks keep their own kwargs
                words = _set(words, flag, value)
            if "--imitate" in words:
                words = _set(words, "--imitate-steps", "256")
            # --ship replaces a shipped agent in agents/pretrained: the small run trains and evaluates, never ships
            words = _drop(_drop(words, "--ship"), "--ship-scenarios")
        elif script == "tune_controllers.py":
            if "--k" in words:
                # with 1-s episodes the ratio bound k = 3 leaves the 48 trials below without a feasible one
                # (measured), and an --export needs one
                words = _set(words, "--k", "1000")
            if "--export" in words:
                # OUT/tuned_gains.json only, never the shipped file; 2 selection episodes per candidate
                words = _set(_drop(words, "--install"), "--selection-episodes", "2")
            elif "--trade-off" in words:
                words = _set(_set(words, "--episodes", "1"), "--episode-seconds", "1")
            elif "--convergence" not in words:
                # 48 trials of one 1-s episode per cell reach the feasible set that an --export after them needs
                # (measured: the first feasible PID trial at 9-16 under the simulation criterion, 25-32 under
                # margins, where an infeasible trial is not even rolled out); about a minute each
                words = _set(_set(_set(words, "--n-trials", "48"), "--episodes", "1"), "--batch", "8")
                words = _set(words, "--episode-seconds", "1")
            words = [w.replace("postgresql://user@host/db", "sqlite:///pg-stand-in.db") for w in words]
        elif script == "export.py":
            # --verify keeps its documented --seeds: at one seed two chaotic loops on `hard` (pid_nominal,
            # ppn_pi_simulation) fail the closed-loop check that 20 seeds pass, so the verdict needs the full size
            if "--ship" in words:
                words = [*_drop(words, "--ship"), "--policy", "all", "--format", "npz", "--out", "exports/ship"]
        elif script == "benchmark.py":
            words = _set(words, "--quick")
            words = _set(words, "--repeats", "1")
        elif script == "delay_tradeoff.py":
            words = _set(words, "--episodes", "2")
        elif script == "docs_numbers.py":
            # --snapshot reads the results the block's commands wrote (small or not) and writes docs/results/ in the
            # workspace; --write would rewrite the checkout's pages, so it is checked instead
            words = [w if w != "--write" else "--check" for w in words]
        elif script == "fuzz.py":
            words = _set(_set(words, "--steps", "3000"), "--num-envs", "2")
        elif script == "disturbance_table.py":
            words = _set(words, "--episodes", "2")
        elif target == "rl_zoo3.train":
            words = [*words, "-n", "512", "--log-folder", "zoo", "--eval-freq", "-1"]
        elif target == "quad_attitude_env.evaluation.study":
            pass
        else:
            raise ValueError(f"no small-size rule for: {part}")
        out.append(shlex.join(words))
    return " && ".join(out) or None


def _script(body: str) -> str:
    """The bash block as one script, each command at a small size (assignments kept, :data:`ELSEWHERE` dropped)."""
    variables, lines = {}, ["set -euo pipefail"]
    for command in commands(body):
        m = re.fullmatch(r"([A-Z_]+)=(.*)", command)
        if m:
            variables[m[1]] = shlex.split(m[2])[0]
            continue
        line = small(command, variables)
        if line is not None:
            lines.append(line)
    return "\n".join(lines)


BASH = blocks("bash")


def test_every_command_shown_has_a_small_size_or_runs_elsewhere():
    for where, _, body in BASH:
        try:
            _script(body)
        except ValueError as error:
            pytest.fail(f"{where}: {error}")


def _bash_params():
    for where, _, body in BASH:
        slow = any(word in body for word in SLOW_WORDS)
        yield pytest.param(where, body, id=where, marks=[pytest.mark.slow] if slow else [])


def _workspace(tmp_path: Path) -> Path:
    """A directory where relative outputs (results/, runs/, exports/, docs/figures/) land, with the inputs the
    commands read (hyperparameter files, the shipped agents) linked in; no command here writes into them."""
    work = tmp_path / "work"
    (work / "docs" / "figures").mkdir(parents=True)
    (work / "agents").mkdir()
    for name in ("hyperparams", "pretrained"):
        (work / "agents" / name).symlink_to(ROOT / "agents" / name)
    return work


@pytest.mark.parametrize("where,body", list(_bash_params()))
def test_bash_block_runs_at_a_small_size(where, body, tmp_path):
    script = _script(body)
    work = _workspace(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(["bash", "-c", script], cwd=work, capture_output=True, text=True, timeout=1800, env=env)
    assert proc.returncode == 0, f"{where}\n{script}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
