"""A griffe extension for the API pages: the docstrings' Sphinx roles as code, linked where the target is shown.

The docstrings keep their Sphinx roles (``:class:`Results```, ``:func:`~quad_attitude_env.rollout.rollout```), which
``help()`` and an editor read as they are. Before mkdocstrings renders them, each role becomes an optional
cross-reference of mkdocs-autorefs around a code span: a link when its target is rendered on an API page, the code
span alone otherwise (an optional reference never fails the strict build). Names resolve as Sphinx resolves them,
in the scope of the object whose docstring holds them (its members, its imports, its parents'); ``~`` shows the
last component only, ``!`` never links, ``title <target>`` shows the title.
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?P<role>[a-z]+):`(?P<body>[^`]+)`")
CODE_SPAN = re.compile(r"(``.+?``)", re.S)


def _target(obj: griffe.Object, name: str) -> str:
    """The full path of ``name`` as seen from ``obj`` (its canonical path when it is re-exported), else ``name``."""
    first, _, rest = name.partition(".")
    try:
        path = obj.resolve(first)
    except (griffe.NameResolutionError, AttributeError, KeyError):
        return name
    full = f"{path}.{rest}" if rest else path
    try:
        found = obj.modules_collection[full]
        return found.final_target.path if found.is_alias else found.path
    except (KeyError, ValueError, AttributeError, griffe.AliasResolutionError, griffe.CyclicAliasError):
        return full


def _parts(body: str) -> tuple[str, str, bool]:
    """A role's ``(title, target, linked)``: ``title <target>``, ``~a.b`` (title ``b``), ``!a`` (not linked)."""
    body = body.strip()
    titled = re.fullmatch(r"(?P<title>.*?)\s*<(?P<target>[^<>]+)>", body)
    title, name = (titled["title"], titled["target"]) if titled else (None, body)
    linked, short = not name.startswith("!"), name.startswith("~")
    name = name.lstrip("!~").lstrip(".")
    if title is None:
        title = name.rsplit(".", 1)[-1] if short else name
    return title, name, linked


def convert(text: str, obj: griffe.Object) -> str:
    """``text`` with every Sphinx role replaced by an optional cross-reference around a code span; a role inside a
    code span (````...````) becomes its bare title there, as code cannot hold a link."""

    def link(m: re.Match[str]) -> str:
        title, name, linked = _parts(m["body"])
        code = f"<code>{html.escape(title)}</code>"
        if not linked:
            return code
        return f'<autoref identifier="{html.escape(_target(obj, name), quote=True)}" optional>{code}</autoref>'

    pieces = CODE_SPAN.split(text)
    for i, piece in enumerate(pieces):
        if i % 2:  # a code span
            pieces[i] = ROLE.sub(lambda m: _parts(m["body"])[0], piece)
        else:
            pieces[i] = ROLE.sub(link, piece)
    return "".join(pieces)


def _walk(obj: griffe.Object, seen: set[int]):
    if id(obj) in seen:
        return
    seen.add(id(obj))
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _walk(member, seen)


class SphinxRoles(griffe.Extension):
    """Rewrites the Sphinx roles of every docstring of a loaded package (see the module's docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        for obj in _walk(pkg, set()):
            if obj.docstring is not None and ":" in obj.docstring.value:
                obj.docstring.value = convert(obj.docstring.value, obj)
