"""Type checks of configuration fields from their annotations, with errors that name the field's dotted path.

Every configuration dataclass (:class:`~quad_attitude_env.scenarios.Scenario` and the configs in it) calls
:func:`check_fields` first in its ``__post_init__``, so a value of the wrong kind is refused the same way
whether it came from ``gym.make`` keyword arguments, a JSON flag of a script or Python code, before any range
check or any work. The rules, by annotation:

- ``float``: a real number that is finite; a bool is not a number, nor is a numeric string (``"10"``);
- ``int``: an integer (an integral float such as ``4.0`` too), not a bool;
- ``bool``: ``True`` or ``False`` only (a string such as ``"no"`` is refused);
- ``str``: a string;
- ``tuple[float, float, float]`` and the like: a list, tuple or 1-D array of exactly that many such numbers;
  ``tuple[float, ...]``: of any length; ``tuple[tuple[float, float, float], ...]``: rows of three;
- ``float | tuple[float, float]``: either form;
- a dataclass: an instance of it.

>>> check_fields(GustTorque(), "disturbances.gust")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from functools import cache
from typing import Any

import numpy as np


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _is_integer(value: Any) -> bool:
    return _is_number(value) and math.isfinite(value) and float(value) == int(value)


def _is_sequence(value: Any) -> bool:
    if isinstance(value, np.ndarray):
        return value.ndim >= 1
    return isinstance(value, list | tuple)


class _Mismatch(Exception):
    """A value does not fit an annotation; ``what`` says what was expected."""

    def __init__(self, what: str):
        super().__init__(what)
        self.what = what


def _describe(annotation: Any) -> str:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is float:
        return "a finite number"
    if annotation is int:
        return "an integer"
    if annotation is bool:
        return "true or false"
    if annotation is str:
        return "a string"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        if all(a is float for a in args):
            return f"{len(args)} finite numbers"
        return f"a list of {len(args)} values"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if isinstance(annotation, type):
        return f"a {annotation.__name__}"
    return str(annotation)


def _plural(annotation: Any) -> str:
    if annotation is float:
        return "finite numbers"
    if annotation is str:
        return "strings"
    return f"values each {_describe(annotation)}"


def _check(value: Any, annotation: Any) -> None:
    """Raise :class:`_Mismatch` unless ``value`` fits ``annotation``."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is float:
        if not _is_number(value):
            raise _Mismatch(_describe(float))
        if not math.isfinite(value):
            raise _Mismatch("finite")
    elif annotation is int:
        if not _is_integer(value):
            raise _Mismatch(_describe(int))
    elif annotation is bool:
        if not isinstance(value, bool | np.bool_):
            raise _Mismatch(_describe(bool))
    elif annotation is str:
        if not isinstance(value, str):
            raise _Mismatch(_describe(str))
    elif origin is tuple:
        if not _is_sequence(value):
            raise _Mismatch(_describe(annotation))
        items = list(value)
        if len(args) == 2 and args[1] is Ellipsis:
            kinds = [args[0]] * len(items)
        elif len(items) != len(args):
            raise _Mismatch(_describe(annotation))
        else:
            kinds = list(args)
        mismatch = None
        for item, kind in zip(items, kinds):
            try:
                _check(item, kind)
            except _Mismatch as exc:
                if exc.what != "finite":
                    raise _Mismatch(_describe(annotation)) from None
                mismatch = exc
        if mismatch is not None:
            raise mismatch
    elif origin in (typing.Union, types.UnionType):
        found = None
        for option in args:
            try:
                _check(value, option)
                return
            except _Mismatch as exc:
                found = exc if exc.what == "finite" else found
        raise found or _Mismatch(_describe(annotation))
    elif isinstance(annotation, type):
        if not isinstance(value, annotation):
            raise _Mismatch(_describe(annotation))


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def check_fields(obj: Any, path: str = "") -> None:
    """``ValueError`` naming ``<path>.<field>`` (the field alone without ``path``) for the first field of the
    dataclass instance ``obj`` whose value does not fit its annotation (rules in the module docstring)."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        try:
            _check(value, hints[f.name])
        except _Mismatch as exc:
            name = f"{path}.{f.name}" if path else f.name
            what = "finite" if exc.what == "finite" else exc.what
            raise ValueError(f"{name} must be {what}, got {value!r}") from None
