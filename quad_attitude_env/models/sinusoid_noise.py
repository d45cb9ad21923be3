"""The paper's disturbance torque, "sinusoidal signals and random noise", as a model (declared once here)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..jit import select
from ..layout import Layout
from ..noise import stream_normal_pair, stream_uniform
from ..validation import check_fields
from . import Model, check_nonneg, register


@dataclass(frozen=True)
class SinusoidNoiseTorque:
    """The paper's "sinusoidal signals and random noise": ``τ_d,j = A_j·sin(ω_j·t + φ_j) + w_j``,
    ``w_j ~ N(0, noise_std_j²)`` white, one value per control step.

    With ``randomize=False`` amplitude, frequency and phase are exactly ``amplitude``, ``frequency`` and
    ``phase``; with ``randomize=True`` the amplitude is uniform in [0, amplitude], the frequency uniform in
    [0.5, 1.5]·frequency and the phase uniform.
    """

    enabled: bool = True
    amplitude: tuple[float, float, float] = (0.01, 0.01, 0.004)
    """Sinusoid amplitude per axis [N·m]."""
    frequency: tuple[float, float, float] = (1.0, 1.3, 0.7)
    """Sinusoid angular frequency per axis [rad/s]."""
    phase: tuple[float, float, float] = (0.0, 0.5, 1.0)
    """Sinusoid phase per axis [rad] (used when not randomized)."""
    noise_std: tuple[float, float, float] = (0.002, 0.002, 0.001)
    """White-noise standard deviation per axis and control step [N·m]."""
    randomize: bool = True

    def __post_init__(self) -> None:
        check_fields(self, "disturbances.sinusoid_noise")
        for name in ("amplitude", "frequency", "noise_std"):
            check_nonneg(f"sinusoid_noise.{name}", getattr(self, name))


CONSTANTS = Layout("SinusoidConst", [("amplitude", 3), ("frequency", 3), ("phase", 3), ("noise_std", 3),
                                     ("randomize", 1)])  # fmt: skip
"""Scenario constants: the config's fields (amplitude and noise 0 when disabled)."""
DRAWS = Layout("SinusoidDraws", [("amplitude", 3), ("frequency", 3), ("phase", 3)])
EPISODE = Layout("SinusoidEpisode", [("amplitude", 3), ("frequency", 3), ("phase", 3)])
"""The episode's amplitude [N·m], angular frequency [rad/s] and phase [rad] per axis."""
_C, _D, _E = CONSTANTS.at, DRAWS.at, EPISODE.at
PAIRS = 2
"""Normal pairs per control step: white noise x, y; z (the fourth normal unused)."""


def pack(cfg: SinusoidNoiseTorque, dt: float) -> dict:
    on = float(cfg.enabled)
    return {"amplitude": np.asarray(cfg.amplitude, dtype=float) * on, "frequency": cfg.frequency, "phase": cfg.phase,
            "noise_std": np.asarray(cfg.noise_std, dtype=float) * on, "randomize": float(cfg.randomize)}  # fmt: skip


def start(i, stream, c, model, z, co, mo, zo):
    """The episode's amplitude, frequency and phase: the config's, or drawn (``randomize``)."""
    rnd = c[co + _C.randomize] != 0.0
    for j in range(3):
        amp, freq, ph = c[co + _C.amplitude + j], c[co + _C.frequency + j], c[co + _C.phase + j]
        model[i, mo + _E.amplitude + j] = select(rnd, amp * stream_uniform(stream, _D.amplitude + j), amp)
        model[i, mo + _E.frequency + j] = select(rnd, freq * (0.5 + stream_uniform(stream, _D.frequency + j)), freq)
        model[i, mo + _E.phase + j] = select(rnd, np.pi * (2.0 * stream_uniform(stream, _D.phase + j) - 1.0), ph)


def torque(i, stream, kk, t, c, model, z, co, mo, zo):
    """``A·sin(ω·t + φ) + w`` [N·m] per axis at time ``t`` of step ``kk``."""
    w0, w1 = stream_normal_pair(stream, kk * PAIRS)
    w2, _ = stream_normal_pair(stream, kk * PAIRS + 1)
    a, f, p, sd = mo + _E.amplitude, mo + _E.frequency, mo + _E.phase, co + _C.noise_std
    return (
        model[i, a] * np.sin(model[i, f] * t + model[i, p]) + c[sd] * w0,
        model[i, a + 1] * np.sin(model[i, f + 1] * t + model[i, p + 1]) + c[sd + 1] * w1,
        model[i, a + 2] * np.sin(model[i, f + 2] * t + model[i, p + 2]) + c[sd + 2] * w2,
    )


MODEL = register(Model("sinusoid_noise", SinusoidNoiseTorque, pack, start, torque, CONSTANTS, DRAWS, EPISODE))
