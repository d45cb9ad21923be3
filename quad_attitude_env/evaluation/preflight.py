"""Checks a long command runs before its work: that what it imports at the end imports now.

A training-seed study imports its report's dependencies (rliable's IQM and probability of improvement, matplotlib's
learning-curve figure, the shipping step) only after the last seed has trained. A missing or broken package there
(rliable → arch on pandas 3: ``TypeError`` at import) would end the study after all its training;
:func:`check_study_imports` finds it before the first seed starts.
"""

from __future__ import annotations

import importlib
import os
import sys
import sysconfig
import traceback
from collections.abc import Sequence

STUDY_IMPORTS = (
    "rliable.library",
    "rliable.metrics",
    "matplotlib.pyplot",
    "quad_attitude_env.evaluation.study",
    "quad_attitude_env.evaluation.shipping",
)
"""The modules a training-seed study imports once its seeds are trained (:func:`~.study.write_study`,
:func:`~.shipping.ship`)."""


class StudyImportError(ImportError):
    """A module a study needs at its end does not import; the message is one line naming the package."""


def origin(exc: BaseException) -> str | None:
    """The top-level package where ``exc`` was raised: the module a ``ModuleNotFoundError`` names, else the package
    of the innermost traceback frame in a file below an entry of ``sys.path``, the standard library's own modules
    left out (None if there is none)."""
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        return exc.name.split(".")[0]
    stdlib = {os.path.abspath(sysconfig.get_path(k)) for k in ("stdlib", "platstdlib")}
    roots = sorted((os.path.abspath(p) for p in sys.path if p), key=len, reverse=True)
    for frame in reversed(traceback.extract_tb(exc.__traceback__)):
        if frame.filename.startswith("<"):  # importlib's frozen frames
            continue
        path = os.path.abspath(frame.filename)
        for root in roots:
            if root in stdlib:
                continue
            if path.startswith(root + os.sep):
                top = os.path.relpath(path, root).split(os.sep)[0]
                return top.removesuffix(".py")
    return None


def check_study_imports(modules: Sequence[str] = STUDY_IMPORTS) -> None:
    """Import each of ``modules`` (default :data:`STUDY_IMPORTS`); :class:`StudyImportError` for the first one that
    fails, whatever it raises, in one line: the module, the package the error came from and the error."""
    for module in modules:
        try:
            importlib.import_module(module)
        except Exception as exc:  # a broken dependency raises anything at import (TypeError, AttributeError...)
            top = module.split(".")[0]
            where = origin(exc)
            package = top if where in (None, top) else f"{top} (through {where})"
            error = " ".join(f"{type(exc).__name__}: {exc}".split())
            raise StudyImportError(
                f"the study's report needs {package}, and `import {module}` fails ({error}); nothing was trained: "
                "fix that install first"
            ) from exc
