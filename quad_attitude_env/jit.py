"""The scalar-style helper registry shared by every kernel module (physics, references, task kernel).

A helper marked :func:`jitable` is written once on scalars-or-columns: under the ``"numpy"`` backend it runs
as plain numpy on index arrays (or scalars), under ``"numba"`` it is registered with
:func:`numba.extending.register_jitable` when the compiled drivers are first built. Only elementwise
operations, no Python branches on values (use :func:`select`).
"""

from __future__ import annotations

import numpy as np

JITABLE: list = []
"""Every helper marked :func:`jitable`, in definition order (registered with numba on first numba use)."""


def jitable(fn):
    """Mark ``fn`` as a helper the numba backend compiles (registered lazily, on first numba use)."""
    JITABLE.append(fn)
    return fn


def select(cond, a, b):
    """``a`` where ``cond`` else ``b`` (``np.where``; a scalar conditional under numba)."""
    return np.where(cond, a, b)


@jitable
def clamp(v, lo, hi):
    """``v`` limited to [lo, hi] (``np.clip``)."""
    return np.minimum(np.maximum(v, lo), hi)


@jitable
def wrap(angle):
    """Wrap an angle [rad] to (−π, π]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
