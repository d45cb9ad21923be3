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

It is registered in one line, ``register(Model(...))``. :func:`drivers` writes (once per set of models, into
a cache folder) a small module that calls every registered model's functions with its offsets and the
kernel's stages, and builds the backend's row drivers from it; numba caches that module's compiled form.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib.util
import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..jit import BACKENDS, jitable
from ..layout import Layout
from ..noise import stream_salt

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
HEADER = 2
"""Per model, ahead of its constants in ``c``: the offsets of its block in the model row and in ``z``."""


def c_blocks(models: tuple[Model, ...], base: int) -> list[int]:
    """Start of each model's block in ``c`` (``base`` = the kernel's :data:`~quad_attitude_env.kernel.CONST`
    width): ``[model-row offset, z offset, constants...]``."""
    starts, at = [], base
    for m in models:
        starts.append(at)
        at += HEADER + m.constants.width
    return starts


def _source(models: tuple[Model, ...], base: int, dt_at: int) -> str:
    starts = c_blocks(models, base)
    lines = [
        '"""Kernel drivers composed from the registered models (written by quad_attitude_env.models; do not edit)."""',
        "import numpy as np",
        "from quad_attitude_env.jit import jitable, prange",
        "from quad_attitude_env.kernel import env_step, env_observe, prime_episode, start_episode",
        "from quad_attitude_env.noise import stream_key",
    ]
    for j, m in enumerate(models):
        for role in ("start", "torque"):
            fn = getattr(m, role)
            lines.append(f"from {fn.__module__} import {fn.__qualname__} as _m{j}_{role}")
    lines += ["", "", "@jitable", "def model_torque(i, key, kk, z, model, c):", f"    t = kk * c[{dt_at}]"]
    if not models:
        lines.append("    return 0.0 * t, 0.0 * t, 0.0 * t")
    for j, (m, at) in enumerate(zip(models, starts)):
        salt = stream_salt(m.name)
        call = f"_m{j}_torque(i, stream_key(key[i], np.uint64({salt})), kk, t, c, model, z, {at + HEADER}, "
        lines.append(f"    d{j} = {call}np.int64(c[{at}]), np.int64(c[{at + 1}]))")
    if models:
        sums = [" + ".join(f"d{j}[{a}]" for j in range(len(models))) for a in range(3)]
        lines.append(f"    return {sums[0]}, {sums[1]}, {sums[2]}")
    lines += ["", "", "@jitable", "def model_start(i, key, c, model, z):"]
    if not models:
        lines.append("    return")
    for j, (m, at) in enumerate(zip(models, starts)):
        salt = stream_salt(m.name)
        lines.append(f"    _m{j}_start(i, stream_key(key[i], np.uint64({salt})), c, model, z, {at + HEADER}, "
                     f"np.int64(c[{at}]), np.int64(c[{at + 1}]))")  # fmt: skip
    lines.append(_ROWS)
    return "\n".join(lines) + "\n"


_ROWS = """

@jitable
def step_row(i, x, z, prev, act, k, key, model, c, out, obs):
    env_step(i, x, z, prev, act, k, key, model, c, out, obs, model_torque(i, key, k[i], z, model, c))


@jitable
def start_row(i, u, key, c, x, z, prev, k, model):
    start_episode(i, u, key, c, x, z, prev, k, model)
    model_start(i, key, c, model, z)


@jitable
def begin_row(i, u, key, c, x, z, prev, k, model, obs):
    start_row(i, u, key, c, x, z, prev, k, model)
    prime_episode(i, x, z, k, key, model, c)
    env_observe(i, x, z, prev, k, model, c, obs)


def step_rows(rows, x, z, prev, act, k, key, model, c, out, obs):
    for j in range(rows.shape[0]):
        for m in range(3):
            if not np.isfinite(act[rows[j], m]):
                return False
    for j in range(rows.shape[0]):
        step_row(rows[j], x, z, prev, act, k, key, model, c, out, obs)
    return True


# The threaded drivers are separate functions, not the ones above compiled again with parallel=True: numba's
# on-disk cache keys a function by its source and signature, not by its compile flags.
def step_rows_threads(rows, x, z, prev, act, k, key, model, c, out, obs):
    for j in range(rows.shape[0]):
        for m in range(3):
            if not np.isfinite(act[rows[j], m]):
                return False
    for j in prange(rows.shape[0]):
        step_row(rows[j], x, z, prev, act, k, key, model, c, out, obs)
    return True


def start_rows(rows, u, key, c, x, z, prev, k, model):
    for j in range(rows.shape[0]):
        start_row(rows[j], u, key, c, x, z, prev, k, model)


def begin_rows(rows, u, key, c, x, z, prev, k, model, obs):
    for j in range(rows.shape[0]):
        begin_row(rows[j], u, key, c, x, z, prev, k, model, obs)


def begin_rows_threads(rows, u, key, c, x, z, prev, k, model, obs):
    for j in prange(rows.shape[0]):
        begin_row(rows[j], u, key, c, x, z, prev, k, model, obs)
"""


def _cache_dir() -> str:
    return os.environ.get("QUAD_ATTITUDE_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "quad_attitude_env")


def _fingerprint(models: tuple[Model, ...], source: str) -> str:
    """Hash of the composed source and of every source file it compiles (the kernel's modules and the
    models'): numba's cache of the composed module is then never stale."""
    from .. import dynamics, jit, kernel, noise, references

    h = hashlib.sha256(source.encode())
    files = {mod.__file__ for mod in (dynamics, jit, kernel, noise, references)}
    files |= {sys.modules[getattr(m, role).__module__].__file__ for m in models for role in ("start", "torque")}
    for path in sorted(f for f in files if f):
        with open(path, "rb") as f:
            h.update(f.read())
    return h.hexdigest()[:16]


_MODULES: dict[str, Any] = {}
_BY_MODELS: dict[tuple[Model, ...], Any] = {}


def composed_module(models: tuple[Model, ...] | None = None):
    """The composed drivers' module of ``models`` (default: the registry), written and imported once."""
    from ..kernel import CONST

    models = tuple(REGISTRY.values()) if models is None else models
    if models in _BY_MODELS:
        return _BY_MODELS[models]
    source = _source(models, CONST.width, CONST.at.dt)
    tag = _fingerprint(models, source)
    if tag not in _MODULES:
        folder = _cache_dir()
        os.makedirs(folder, exist_ok=True)
        path = os.path.join(folder, f"drivers_{tag}.py")
        if not os.path.exists(path):
            tmp = f"{path}.{os.getpid()}.tmp"
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(source)
            os.replace(tmp, path)
        name = f"quad_attitude_env_drivers_{tag}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        _MODULES[tag] = module
    _BY_MODELS[models] = _MODULES[tag]
    return _MODULES[tag]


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
