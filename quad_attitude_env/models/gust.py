"""Wind-gust torque, a first-order Gauss–Markov process per axis, as a model (declared once here)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..jit import select
from ..layout import Layout
from ..noise import stream_normal_pair
from ..validation import check_fields
from . import Model, check_nonneg, register


@dataclass(frozen=True)
class GustTorque:
    """Wind-gust torque: a first-order Gauss–Markov process per axis (the low-frequency part of a Dryden
    spectrum seen as torque) with stationary standard deviation ``std`` and correlation time ``tau``."""

    enabled: bool = True
    std: tuple[float, float, float] = (0.01, 0.01, 0.004)
    """Stationary standard deviation per axis [N·m]."""
    tau: float = 0.5
    """Correlation time [s]."""

    def __post_init__(self) -> None:
        check_fields(self, "disturbances.gust")
        check_nonneg("disturbances.gust.std", self.std)
        if not self.tau > 0:
            raise ValueError(f"gust.tau must be > 0, got {self.tau!r}")


CONSTANTS = Layout("GustConst", [("std", 3), ("decay", 1), ("drive", 1)])
"""Stationary std [N·m] (0 when disabled), the one-step decay ``a = exp(−dt/τ)`` and drive ``√(1 − a²)``."""
STATE = Layout("GustState", [("torque", 3)])
"""The gust torque of the last step [N·m]."""
_C, _S = CONSTANTS.at, STATE.at
PAIRS = 2
"""Normal pairs per control step: x, y; z (the fourth normal unused)."""


def pack(cfg: GustTorque, dt: float) -> dict:
    a = float(np.exp(-dt / cfg.tau))
    return {"std": np.asarray(cfg.std, dtype=float) * float(cfg.enabled), "decay": a, "drive": np.sqrt(1.0 - a * a)}


def start(i, stream, c, model, z, co, mo, zo):
    for j in range(3):
        z[i, zo + _S.torque + j] = 0.0


def torque(i, stream, kk, t, c, model, z, co, mo, zo):
    """The gust torque [N·m] of step ``kk``, advancing the state (started from the stationary distribution at
    ``kk = 0``)."""
    g0, g1 = stream_normal_pair(stream, kk * PAIRS)
    g2, _ = stream_normal_pair(stream, kk * PAIRS + 1)
    first = kk == 0
    a, b, gs, zg = c[co + _C.decay], c[co + _C.drive], co + _C.std, zo + _S.torque
    gust0 = select(first, c[gs] * g0, a * z[i, zg] + b * c[gs] * g0)
    gust1 = select(first, c[gs + 1] * g1, a * z[i, zg + 1] + b * c[gs + 1] * g1)
    gust2 = select(first, c[gs + 2] * g2, a * z[i, zg + 2] + b * c[gs + 2] * g2)
    z[i, zg], z[i, zg + 1], z[i, zg + 2] = gust0, gust1, gust2
    return gust0, gust1, gust2


MODEL = register(Model("gust", GustTorque, pack, start, torque, CONSTANTS, state=STATE))
