"""What a policy provider is, and where the evaluation finds them: the built-in policy names come from packages
above the env core, which register themselves; the core never imports them.

A **policy provider** (:class:`PolicyProvider`) is an object that lists the built-in policy names it owns and
builds them for an env. A package offers one under the entry-point group :data:`GROUP` in its
``pyproject.toml``::

    [project.entry-points."quad_attitude_env.policies"]
    classical = "controllers.policies:PROVIDER"
    learned = "agents.policies:PROVIDER"

so :func:`quad_attitude_env.evaluation.make_policy` resolves ``"pid"`` and ``"ppo"`` after a bare
``import quad_attitude_env.evaluation``, and a third-party package adds its own names the same way (as pytest
plugins or Gymnasium environments register). :func:`add_provider` registers one at run time (a test file, a
notebook). Each name belongs to one provider; two providers listing the same name is an error.

Besides :meth:`~PolicyProvider.names` and :meth:`~PolicyProvider.make`, a provider may offer, and the evaluation
asks for them with ``getattr``:

- ``unavailable(name) -> str | None``: why a name cannot be built on this install (None: it can), cheaply, with
  no heavy import (the learned agents check for their shipped model file);
- ``load(spec) -> policy | None``: a policy from a path it recognizes (a saved run, a ``.zip``), else None;
- ``model_path(spec) -> str | None``: the file a spec loads from, recorded with its hash;
- ``operating_point(policy, scenario, seeds) -> dict | None``: an analysis of a policy's loops in flight;
- ``pretrained_dir``: the folder of its shipped models.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

GROUP = "quad_attitude_env.policies"
"""The entry-point group under which packages register their policy providers."""


@runtime_checkable
class PolicyProvider(Protocol):
    """A source of built-in policy names (see the module docstring)."""

    kind: str
    """How its policies are called in listings and messages ("classical", "learned", …)."""
    rank: int
    """Where its names stand in the listing of every built-in name (lower first; ties by ``kind``)."""

    def names(self) -> Sequence[str]:
        """Its built-in names, in listing order."""
        ...

    def make(self, name: str, env: Any) -> Any:
        """The policy called ``name`` for ``env`` (``ValueError`` if it is not available here)."""
        ...


_ADDED: list[Any] = []
_FOUND: list[Any] | None = None


def add_provider(provider: Any) -> Any:
    """Register ``provider`` at run time (beside the entry points); returns it."""
    if not isinstance(provider, PolicyProvider):
        raise TypeError(f"{provider!r} is not a PolicyProvider (kind, rank, names(), make(name, env))")
    _ADDED.append(provider)
    return provider


def remove_provider(provider: Any) -> None:
    """Undo :func:`add_provider`."""
    if provider in _ADDED:
        _ADDED.remove(provider)


def _discovered() -> list[Any]:
    global _FOUND
    if _FOUND is None:
        found = []
        for ep in entry_points(group=GROUP):
            provider = ep.load()
            if not isinstance(provider, PolicyProvider):
                raise TypeError(f"entry point {ep.name} = {ep.value} ({GROUP}) is not a PolicyProvider")
            found.append(provider)
        _FOUND = found
    return _FOUND


def providers() -> list[Any]:
    """Every provider (entry points, then run-time ones), in listing order."""
    return sorted([*_discovered(), *_ADDED], key=lambda p: (p.rank, p.kind))


def builtin_names(kind: str | None = None) -> tuple[str, ...]:
    """Every built-in name of every provider (of ``kind`` only, if given), each once; ``ValueError`` if two
    providers list the same name."""
    seen: dict[str, Any] = {}
    for p in providers():
        for name in p.names():
            if name in seen and seen[name] is not p:
                raise ValueError(f"policy name {name!r} is listed by two providers: {seen[name].kind}, {p.kind}")
            seen[name] = p
    return tuple(n for n, p in seen.items() if kind is None or p.kind == kind)


def provider_of(name: str) -> Any | None:
    """The provider that lists ``name``, or None."""
    for p in providers():
        if name in p.names():
            return p
    return None
