"""The kernel drivers of a set of models, composed from first-class functions (no source is written).

Each model contributes two calls, its ``torque`` and its ``start``, with its offsets in ``c``, in the model row
and in ``z`` and the salt of its stream. :func:`compose` chains them into ``model_torque`` and ``model_start``
(closures over the model's functions and offsets: numba compiles a captured jitted function as a direct call, so
the chain costs what a hand-written sum of the calls would), then builds the row drivers on top: ``step_row``
(the models' torque, then :func:`~quad_attitude_env.kernel.env_step`), ``start_row`` and ``begin_row``, and the
loops over rows that numba compiles (serial and threaded).

Following ``env.step`` into the physics: :meth:`~quad_attitude_env.task.AttitudeTask.step` calls the backend's
``Drivers.step`` (:func:`quad_attitude_env.models.drivers`), which is ``step_rows`` below, which calls
``step_row`` per row: the models' torques here, and the kernel's stages in
:func:`quad_attitude_env.kernel.env_step`.

numba's on-disk cache keys a closure by its code and by the values it captures (pickled), so each set of models
has its own cache entry; ``stamp`` (a hash of the kernel's and the models' source files) is captured by every
driver so that an edit to any of them invalidates the entry.
"""

from __future__ import annotations

import hashlib
import sys
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..jit import jitable, prange
from ..kernel import env_observe, env_step, prime_episode, start_episode
from ..noise import stream_key, stream_salt

HEADER = 2
"""Per model, ahead of its constants in ``c``: the offsets of its block in the model row and in ``z``."""


def c_blocks(models: tuple, base: int) -> list[int]:
    """Start of each model's block in ``c`` (``base`` = the kernel's :data:`~quad_attitude_env.kernel.CONST`
    width): ``[model-row offset, z offset, constants...]``."""
    starts, at = [], base
    for m in models:
        starts.append(at)
        at += HEADER + m.constants.width
    return starts


def _no_torque(dt_at: int):
    @jitable
    def model_torque(i, key, kk, z, model, c):
        t = kk * c[dt_at]
        return 0.0 * t, 0.0 * t, 0.0 * t

    return model_torque


def _first_torque(torque, salt: int, at: int, dt_at: int):
    @jitable
    def model_torque(i, key, kk, z, model, c):
        t = kk * c[dt_at]
        return torque(i, stream_key(key[i], np.uint64(salt)), kk, t, c, model, z, at + HEADER,
                      np.int64(c[at]), np.int64(c[at + 1]))  # fmt: skip

    return model_torque


def _next_torque(before, torque, salt: int, at: int, dt_at: int):
    """``before``'s torque plus this model's, summed in registration order (d0 + d1 + …, left to right)."""

    @jitable
    def model_torque(i, key, kk, z, model, c):
        d = before(i, key, kk, z, model, c)
        t = kk * c[dt_at]
        e = torque(i, stream_key(key[i], np.uint64(salt)), kk, t, c, model, z, at + HEADER,
                   np.int64(c[at]), np.int64(c[at + 1]))  # fmt: skip
        return d[0] + e[0], d[1] + e[1], d[2] + e[2]

    return model_torque


@jitable
def _no_start(i, key, c, model, z):
    return


def _next_start(before, start, salt: int, at: int):
    @jitable
    def model_start(i, key, c, model, z):
        before(i, key, c, model, z)
        start(i, stream_key(key[i], np.uint64(salt)), c, model, z, at + HEADER, np.int64(c[at]), np.int64(c[at + 1]))

    return model_start


def _chains(models: tuple, base: int, dt_at: int) -> tuple[Any, Any]:
    """``(model_torque, model_start)`` of ``models``: every model's call with its offsets, in registration order."""
    torque, start = _no_torque(dt_at), _no_start
    for j, (m, at) in enumerate(zip(models, c_blocks(models, base), strict=True)):
        salt = stream_salt(m.name)
        torque = _first_torque(m.torque, salt, at, dt_at) if j == 0 else _next_torque(torque, m.torque, salt, at, dt_at)
        start = _next_start(start, m.start, salt, at)
    return torque, start


def _rows(model_torque, model_start):
    """The row functions over the models' chains (each a :func:`jitable` helper)."""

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

    return step_row, start_row, begin_row


@jitable
def finite_actions(rows, act) -> bool:
    """Whether every action of ``rows`` is finite (a step with one that is not touches nothing)."""
    for j in range(rows.shape[0]):
        for m in range(3):
            if not np.isfinite(act[rows[j], m]):
                return False
    return True


def _loops(step_row, start_row, begin_row, stamp: int) -> dict[str, Any]:
    """The loops over rows numba compiles. The threaded ones are separate functions, not the serial ones compiled
    again with parallel=True: numba's on-disk cache keys a function by its code and captures, not its flags."""

    def step_rows(rows, x, z, prev, act, k, key, model, c, out, obs):
        if stamp < 0 or not finite_actions(rows, act):  # stamp < 0 never: it keys the cache on the sources
            return False
        for j in range(rows.shape[0]):
            step_row(rows[j], x, z, prev, act, k, key, model, c, out, obs)
        return True

    def step_rows_threads(rows, x, z, prev, act, k, key, model, c, out, obs):
        if stamp < 0 or not finite_actions(rows, act):
            return False
        for j in prange(rows.shape[0]):
            step_row(rows[j], x, z, prev, act, k, key, model, c, out, obs)
        return True

    def start_rows(rows, u, key, c, x, z, prev, k, model):
        if stamp < 0:
            return
        for j in range(rows.shape[0]):
            start_row(rows[j], u, key, c, x, z, prev, k, model)

    def begin_rows(rows, u, key, c, x, z, prev, k, model, obs):
        if stamp < 0:
            return
        for j in range(rows.shape[0]):
            begin_row(rows[j], u, key, c, x, z, prev, k, model, obs)

    def begin_rows_threads(rows, u, key, c, x, z, prev, k, model, obs):
        if stamp < 0:
            return
        for j in prange(rows.shape[0]):
            begin_row(rows[j], u, key, c, x, z, prev, k, model, obs)

    return {"step_rows": step_rows, "step_rows_threads": step_rows_threads, "start_rows": start_rows,
            "begin_rows": begin_rows, "begin_rows_threads": begin_rows_threads}  # fmt: skip


def source_stamp(models: tuple) -> int:
    """A hash of every source file the drivers compile (the kernel's modules and the models'), as a positive
    int63: captured by the drivers, it keys numba's cache, which is then never stale."""
    from .. import dynamics, jit, kernel, noise, references

    files = {mod.__file__ for mod in (dynamics, jit, kernel, noise, references)} | {__file__}
    files |= {sys.modules[getattr(m, role).__module__].__file__ for m in models for role in ("start", "torque")}
    h = hashlib.sha256()
    for path in sorted(f for f in files if f):
        with open(path, "rb") as f:
            h.update(f.read())
    return int.from_bytes(h.digest()[:8], "little") >> 1


def compose(models: tuple, base: int, dt_at: int) -> SimpleNamespace:
    """The composed drivers of ``models``: ``model_torque``, ``model_start``, ``step_row``, ``start_row``,
    ``begin_row`` and the loops of :func:`_loops` (plain functions; :func:`quad_attitude_env.models.drivers`
    compiles them for numba or wraps them for numpy)."""
    model_torque, model_start = _chains(models, base, dt_at)
    step_row, start_row, begin_row = _rows(model_torque, model_start)
    return SimpleNamespace(model_torque=model_torque, model_start=model_start, step_row=step_row,
                           start_row=start_row, begin_row=begin_row,
                           **_loops(step_row, start_row, begin_row, source_stamp(models)))  # fmt: skip
