"""One command-line style for every script: a dataclass of options becomes an argparse parser.

Each field made with :func:`option` is a flag ``--field-name`` with the field's default, its help text, its
choices and any other ``argparse`` keyword. Types come from the annotation: ``bool`` is a switch (``--x`` when
the default is off, ``--no-x`` when it is on),
``int``/``float``/``str`` are parsed as such, ``list[...]`` takes several values, ``dict`` a JSON object.
``--help`` shows every flag with its help, default and choices. A user mistake ends the script with one line,
``<prog>: error: <what is wrong and the valid names>``, and exit status 2, before any work starts.

>>> @dataclass
... class Args:
...     episodes: int = option(20, "episodes per policy")
...     scenario: str = option("default", "scenario preset", choices=("seed", "default", "hard"))
>>> parse(Args, ["--episodes", "5"], description="Example.").episodes
5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")


class Parser(argparse.ArgumentParser):
    """``ArgumentParser`` whose errors are one line (no usage block) on stderr, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's own line breaks; every flag's help ends with its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" not in text and action.default is not argparse.SUPPRESS and action.option_strings:
            if not isinstance(action, argparse._StoreTrueAction | argparse._StoreFalseAction):
                text += " (default: %(default)s)"
        return text


def option(
    default: Any, help: str, *, choices: Sequence[Any] | None = None, flag: str | None = None, **kwargs: Any
) -> Any:
    """A dataclass field that is a command-line flag: its ``default``, ``help`` text, ``choices``, the flag's
    name if it is not ``--field-name``, and further ``argparse.add_argument`` keywords (``metavar``, ``nargs``)."""
    meta = {"help": help, "choices": None if choices is None else tuple(choices), "flag": flag, "kwargs": kwargs}
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata={"cli": meta})
    return dataclasses.field(default=default, metadata={"cli": meta})


def flag_name(field_name: str) -> str:
    return "--" + field_name.replace("_", "-")


def _kind(annotation: Any) -> tuple[Any, bool]:
    """(scalar type, is a list) of a field's annotation (``X | None`` counts as ``X``)."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _kind(args[0])
    if origin is list:
        (item,) = typing.get_args(annotation) or (str,)
        return item, True
    if origin is dict or annotation is dict:
        return dict, False
    return annotation, False


def json_object(text: str) -> dict[str, Any]:
    """``argparse`` type of a JSON-object flag."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object like '{{\"episode_seconds\": 1}}', got {text!r}")
    return value


def build_parser(
    cls: type, description: str, prog: str | None = None, defaults: Mapping[str, Any] | None = None
) -> Parser:
    """The parser of dataclass ``cls``: one flag per field with :func:`option` metadata; ``defaults`` replaces
    fields' defaults (one dataclass, several scripts)."""
    defaults = dict(defaults or {})
    parser = Parser(prog=prog, description=description, formatter_class=HelpFormatter)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        meta = f.metadata.get("cli")
        if meta is None:
            continue
        kind, many = _kind(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        default = defaults.get(f.name, default)
        kwargs: dict[str, Any] = {"default": default, "help": meta["help"], "dest": f.name}
        if meta["choices"] is not None:
            kwargs["choices"] = meta["choices"]
        name = meta["flag"] or flag_name(f.name)
        if kind is bool:
            kwargs["action"] = "store_false" if default else "store_true"
            if default and meta["flag"] is None:
                name = "--no-" + f.name.replace("_", "-")
        else:
            kwargs["type"] = json_object if kind is dict else kind
            if many:
                kwargs["nargs"] = "+"
        kwargs.update(meta["kwargs"])
        parser.add_argument(name, **kwargs)
    return parser


def parse(
    cls: type[T],
    argv: Sequence[str] | None,
    description: str,
    prog: str | None = None,
    checks: Sequence[Callable[[T], None]] = (),
    defaults: Mapping[str, Any] | None = None,
) -> T:
    """Parse ``argv`` (default ``sys.argv[1:]``) into an instance of ``cls``; then run each of ``checks`` on it.
    A check raises ``ValueError`` with a message naming the flag; that ends the script with one error line."""
    parser = build_parser(cls, description, prog, defaults)
    ns = parser.parse_args(argv)
    args = cls(**vars(ns))  # fields without option() keep their defaults
    for check in checks:
        try:
            check(args)
        except ValueError as exc:
            parser.error(str(exc))
    return args


def check_writable_dir(path: str | os.PathLike, flag: str = "--out") -> None:
    """``ValueError`` naming ``flag`` unless ``path`` is (or can be created as) a directory we can write in.
    Writes and removes a probe file; directories it had to create for that are removed again (the run creates
    its output directory when it starts writing, so a run refused later leaves none behind)."""
    path = os.fspath(path)
    created = []
    head = os.path.abspath(path)
    while not os.path.exists(head) and os.path.dirname(head) != head:
        created.append(head)
        head = os.path.dirname(head)
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-probe-"):
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path!r} is not a writable directory ({exc.strerror or exc})") from None
    finally:
        for directory in created:
            try:
                os.rmdir(directory)
            except OSError:
                break


def fail(message: str, prog: str | None = None) -> NoReturn:
    """End the script with the one-line error format of :class:`Parser` (for mistakes found after parsing)."""
    name = prog or os.path.basename(sys.argv[0])
    sys.stderr.write(f"{name}: error: {message}\n")
    raise SystemExit(2)
