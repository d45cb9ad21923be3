"""Plug-in models of the task, each declared once, and the kernel drivers composed from them.

A :class:`Model` (today: a disturbance torque) holds, in its own module,

- ``config``: its parameters, a frozen dataclass with units in field docstrings and an ``enabled`` switch;
- ``constants``: the layout of its scenario constants in ``c`` and ``pack(config, dt) -> {field: value}``;
- ``draws``: the layout of its per-episode uniforms, read by name from its own stream
  (:func:`~quad_attitude_env.noise.stream_uniform` of the episode key salted with the model's name), so adding
  a model shifts no other model's draws;
- ``episode``: the layout of its per-episode constants in the model row, and ``state``: its per-env state in
  the filter state ``z``;
- ``start(i, stream, c, model, z, co, mo, zo)``: the episode start (constants from its draws), and
  ``torque(i, stream, kk, t, c, model, z, co, mo, zo) -> (τx, τy, τz)`` [N·m]: the torque held over control
  step ``kk`` (time ``t`` [s]); ``co``, ``mo``, ``zo`` are the offsets of its blocks in ``c``, the model row and
  ``z``. Both are :func:`~quad_attitude_env.jit.jitable` (made so by :class:`Model`).

It is registered in one line, ``register(Model(...))``. :func:`drivers` composes (once per set of models)
the row drivers that call every registered model's functions with its offsets and the kernel's stages, from
the functions themselves (:mod:`.compose`: closures over jitted functions, no source written), and builds the
backend's drivers from them; numba caches their compiled form.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..jit import BACKENDS, jitable
from ..layout import Layout

NO_FIELDS = Layout("Empty", [])


def check_nonneg(name: str, values: Any) -> None:
    """Raise ``ValueError`` naming ``name`` unless every value is finite and >= 0."""
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {values!r}")


@dataclass(frozen=True)
class Model:
    """A disturbance-torque model (see the module docstring)."""

    name: str
    """Name: the key of its config in :class:`~quad_attitude_env.disturbances.DisturbanceConfig` and of its
    stream."""
    config: type
    """Its parameters' frozen dataclass (with ``enabled``)."""
    pack: Callable[[Any, float], dict]
    """``pack(config, dt)``: its constants by field of ``constants`` (``dt``: the control step [s])."""
    start: Callable
    torque: Callable
    constants: Layout = NO_FIELDS
    draws: Layout = NO_FIELDS
    episode: Layout = NO_FIELDS
    state: Layout = NO_FIELDS

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"model name must be an identifier, got {self.name!r}")
        if not (
            dataclasses.is_dataclass(self.config) and "enabled" in {f.name for f in dataclasses.fields(self.config)}
        ):
            raise ValueError(f"model {self.name}: config must be a dataclass with an `enabled` field")
        jitable(self.start)
        jitable(self.torque)

    def constants_row(self, config: Any, dt: float) -> np.ndarray:
        """Its block of ``c``: its constants packed (zero torque when disabled is the model's business)."""
        return self.constants.pack(1, **self.pack(config, dt))[0]


REGISTRY: dict[str, Model] = {}
"""The registered models, in registration order (the order their torques are summed in)."""


def register(model: Model) -> Model:
    """Register ``model`` (one line in its module); a name registered twice raises."""
    if model.name in REGISTRY and REGISTRY[model.name] is not model:
        raise ValueError(f"a model named {model.name!r} is already registered")
    REGISTRY[model.name] = model
    return model


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


@contextlib.contextmanager
def registered(model: Model) -> Iterator[Model]:
    """``model`` registered for the duration of the block (tests)."""
    register(model)
    try:
        yield model
    finally:
        unregister(model.name)


def plugin_default(model: Model) -> Any:
    """A plug-in's config where a scenario does not configure it: its defaults, switched off."""
    return dataclasses.replace(model.config(), enabled=False)


def config_of(disturbances: Any, model: Model) -> Any:
    """The scenario's config of ``model``: the field of that name of ``disturbances`` if it has one (the
    built-in models), else the plug-in's entry in ``disturbances.models`` (set per scenario, e.g.
    ``make_scenario("default", disturbances={"my_model": True})``), else its defaults switched off: a
    registered plug-in runs only where a scenario turns it on."""
    if hasattr(disturbances, model.name):
        return getattr(disturbances, model.name)
    return dict(getattr(disturbances, "models", ())).get(model.name) or plugin_default(model)


# ---- composition -----------------------------------------------------------------------------------------
_BY_MODELS: dict[tuple[Model, ...], Any] = {}


def composed_module(models: tuple[Model, ...] | None = None):
    """The composed drivers of ``models`` (default: the registry), built once per set of models from their
    functions (:func:`quad_attitude_env.models.compose.compose`; nothing is written or imported from a file)."""
    from ..kernel import CONST
    from .compose import compose

    models = tuple(REGISTRY.values()) if models is None else models
    if models not in _BY_MODELS:
        _BY_MODELS[models] = compose(models, CONST.width, CONST.at.dt)
    return _BY_MODELS[models]


_DRIVERS: dict[tuple[str, int], Any] = {}


def drivers(backend: str, models: tuple[Model, ...] | None = None):
    """The :class:`~quad_attitude_env.kernel.Drivers` of ``backend`` for ``models`` (default: the registered
    ones; numba compiles or loads its cache on first use of each set of models)."""
    from .. import kernel

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    mod = composed_module(models)
    key = (backend, id(mod))
    if key not in _DRIVERS:
        if backend == "numpy":
            nd = kernel.numpy_driver
            step = kernel.finite_guard(nd(mod.step_row))
            observe, prime, begin = nd(kernel.env_observe), nd(kernel.prime_episode), nd(mod.begin_row)
            d = kernel.Drivers(step, observe, nd(mod.start_row), prime, begin, step, begin)
        else:
            from ..jit import njit

            d = kernel.Drivers(
                njit(mod.step_rows), kernel.numba_loop("observe"), njit(mod.start_rows), kernel.numba_loop("prime"),
                njit(mod.begin_rows), njit(mod.step_rows_threads, parallel=True),
                njit(mod.begin_rows_threads, parallel=True),
            )  # fmt: skip
        _DRIVERS[key] = d
    return _DRIVERS[key]
