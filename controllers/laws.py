"""The one registry of classical control laws: each law described once, every consumer derived from it.

A :class:`Law` names a controller class (a :class:`~controllers.base.BatchController` with its ``PARAMS``
dataclass and its ``PRESETS``) and everything the rest of the house does with it:

- ``policies``: the evaluation's built-in names and the preset each one flies (``"pid": "tuned"``);
- ``space``: the tuner's search space (:class:`~controllers.space.SearchSpace`), or None if it is not tuned;
- ``c_block``: ``(controller, prefix) -> CBlock``, its C99 form (:mod:`controllers.c_source`), or None;
- ``onnx_law``: ``(graph, controller, obs, state, fresh) -> action``, its ONNX form on the graph builder of
  :mod:`controllers.onnx_ops`, or None;
- ``linear_row``: ``(controller, axis) -> control.StateSpace``, its analytic loop at zero error
  (:func:`controllers.margins.controller_row`); None means the generic linearization of
  :mod:`controllers.linear` (the law's ``jacobians`` if it is :class:`~controllers.linear.Linearizable`, else
  finite differences of ``predict``) gives its margins;
- ``residual_base``: whether a learned residual may sit on it (and so whether DAgger may imitate it);
- ``operating_point``: ``(controller, scenario, seeds) -> dict``, an analysis of its loops as they fly, or None.

A law registers itself in its own module, in one call (``register(Law(...))``); the built-ins do so in
:mod:`controllers.pid` and :mod:`controllers.ppn_pi`. A law registered from anywhere else (a test file, a
third-party package) is seen by every consumer at once: the policy names, the tuner, the margins, C/ONNX/npz
export and the residual bases read this registry when they run, never a copy of it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "LAWS",
    "Law",
    "LiveView",
    "law_named",
    "law_of",
    "law_of_class",
    "policy_presets",
    "register",
    "residual_bases",
    "unregister",
]


@dataclass(frozen=True)
class Law:
    """One classical control law and what every consumer needs of it (see the module docstring)."""

    name: str
    """Its short name: the tuner's ``--controller``, the residual ``base`` and the prefix of its entries in
    ``tuned_gains.json`` (``<name>_<preset>``)."""
    cls: type
    """The controller class (``PARAMS``, ``PRESETS``, ``DEFAULT_PRESET``, ``from_env``)."""
    policies: Mapping[str, str] = field(default_factory=dict)
    """Built-in policy names → the preset each one flies."""
    space: Any = None
    c_block: Callable[..., Any] | None = None
    onnx_law: Callable[..., Any] | None = None
    linear_row: Callable[..., Any] | None = None
    residual_base: bool = True
    operating_point: Callable[..., Any] | None = None

    @property
    def params(self) -> type:
        """The law's parameter dataclass."""
        return self.cls.PARAMS

    @property
    def presets(self) -> Mapping[str, Callable[..., Any]]:
        """The law's named parameter sets (``from_env(env, name)``)."""
        return self.cls.PRESETS

    def build(self, env: Any, preset: Any = None) -> Any:
        """The controller for ``env`` with ``preset`` (a preset name, a dict of fields or a params object)."""
        return self.cls.from_env(env, preset)


LAWS: dict[str, Law] = {}
"""Registered laws by name, in registration order."""


def register(law: Law) -> Law:
    """Add ``law`` (or replace a law of the same name and class); ``ValueError`` if one of its policy names is
    taken by another law."""
    for other in LAWS.values():
        clash = set(other.policies) & set(law.policies)
        if other.name != law.name and clash:
            raise ValueError(f"law {law.name!r}: policy names {sorted(clash)} already belong to {other.name!r}")
    LAWS[law.name] = law
    return law


def unregister(name: str) -> None:
    """Remove a law (a plug-in's tests clean up after themselves)."""
    LAWS.pop(name, None)


def law_named(name: str) -> Law:
    """The law registered as ``name``; ``ValueError`` listing the names otherwise."""
    if name not in LAWS:
        raise ValueError(f"unknown classical law {name!r}; registered: {sorted(LAWS)}")
    return LAWS[name]


def law_of(controller: Any) -> Law | None:
    """The law of a controller object (its class or the nearest registered base class), or None if it is not a
    registered classical law (a learned agent, a residual)."""
    by_class = {law.cls: law for law in LAWS.values()}
    for cls in type(controller).__mro__:
        if cls in by_class:
            return by_class[cls]
    return None


def law_of_class(class_name: str) -> Law:
    """The law whose class is called ``class_name`` (as the exported configs record it)."""
    for law in LAWS.values():
        if law.cls.__name__ == class_name:
            return law
    valid = sorted(law.cls.__name__ for law in LAWS.values())
    raise ValueError(f"unknown base controller class {class_name!r}; valid: {valid}")


def policy_presets() -> dict[str, tuple[Law, str]]:
    """Every built-in classical policy name → (its law, its preset), in registration order."""
    return {name: (law, preset) for law in LAWS.values() for name, preset in law.policies.items()}


def residual_bases() -> dict[str, Law]:
    """The laws a residual may sit on, by name."""
    return {name: law for name, law in LAWS.items() if law.residual_base}


class LiveView(Mapping):
    """A read-only mapping computed from the registry at each access (``tuning.SPACES``, ``BASE_PRESETS``), so a
    law registered after the consumer was imported is seen too."""

    def __init__(self, compute: Callable[[], Mapping[str, Any]]):
        self._compute = compute

    def __getitem__(self, key: str) -> Any:
        return self._compute()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._compute())

    def __len__(self) -> int:
        return len(self._compute())

    def __repr__(self) -> str:
        return f"LiveView({dict(self._compute())!r})"
