"""The package's optional parts: which extra of ``pyproject.toml`` each needs, and the one check for it.

``pip install quad-attitude`` is the core: the env, the classical controllers, the shipped learned agents (read
from their exported ``.npz`` weights, no torch), the evaluation and both suites, and the C export. The rest comes
with an extra (:data:`EXTRAS`): training, training-seed studies and SB3 ``.zip`` models need ``[train]`` (torch,
stable-baselines3, ...), the controller tuning ``[tune]`` (Optuna), the ONNX export ``[export]``.

:func:`require_extra` is the one check every command and loader calls before it starts: a missing extra is one
line naming the extra and its install command, e.g. ::

    quad-attitude-train: training needs the [train] extra: pip install 'quad-attitude[train]' (missing: torch)

It finds modules without importing them (:func:`importlib.util.find_spec`), so it costs nothing when all is there.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Sequence

DISTRIBUTION = "quad-attitude"
"""The name ``pip install`` knows the package by."""

EXTRAS: dict[str, tuple[str, ...]] = {
    "train": ("torch", "stable_baselines3", "sb3_contrib", "tensorboard", "rich", "rliable", "pandas"),
    "tune": ("optuna", "cmaes"),
    "export": ("onnx", "onnxruntime"),
}
"""Extra -> the modules (import names) it installs; keep in step with ``[project.optional-dependencies]``."""


class MissingExtra(ModuleNotFoundError):
    """An optional part of the package is not installed; the message is one line naming the extra to install."""

    def __init__(self, message: str, extra: str, missing: Sequence[str]):
        super().__init__(message, name=missing[0] if missing else None)
        self.extra = extra
        self.missing = tuple(missing)


def missing_modules(modules: Sequence[str]) -> list[str]:
    """The ones of ``modules`` that cannot be imported here (found by their spec, nothing imported)."""
    out = []
    for module in modules:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):  # a parent package missing, or a finder refusing the name
            found = False
        if not found:
            out.append(module)
    return out


def require_extra(extra: str, what: str, modules: Sequence[str] | None = None, *, command: bool = False) -> None:
    """Check that the ``[extra]`` extra is installed (its :data:`EXTRAS` modules, or only ``modules``) before
    ``what`` (e.g. ``"training"``) starts.

    Missing: :class:`MissingExtra` with the one-line message ``<what> needs the [<extra>] extra: pip install
    'quad-attitude[<extra>]' (missing: <modules>)``; with ``command=True`` (a command's own check, before any work)
    that line goes to stderr after the command's name and the process exits with status 2, no traceback."""
    missing = missing_modules(EXTRAS[extra] if modules is None else modules)
    if not missing:
        return
    message = (
        f"{what} needs the [{extra}] extra: pip install '{DISTRIBUTION}[{extra}]' (missing: {', '.join(missing)})"
    )
    if command:
        sys.stderr.write(f"{os.path.basename(sys.argv[0])}: {message}\n")
        raise SystemExit(2)
    raise MissingExtra(message, extra, missing)
