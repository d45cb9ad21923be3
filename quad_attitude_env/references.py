"""Attitude references: sums of sinusoids per axis, with analytic rates.

A reference is ``y_d,j(t) = Σ_k A_jk · sin(ω_jk·t + φ_jk)`` [rad] for axis j ∈ (roll, pitch, yaw); its rate is
``Σ_k A_jk·ω_jk·cos(ω_jk·t + φ_jk)`` [rad/s]. Arrays have shape (N, 3, K) for N envs and K components.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class Reference(NamedTuple):
    amplitude: np.ndarray
    """(N, 3, K) [rad]."""
    omega: np.ndarray
    """(N, 3, K) [rad/s]."""
    phase: np.ndarray
    """(N, 3, K) [rad]."""


def evaluate(ref: Reference, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Reference angles [rad] and Euler-angle rates [rad/s], each (N, 3), at times ``t`` [s] (scalar or (N,))."""
    t = np.reshape(np.asarray(t, dtype=float), (-1, 1, 1))
    arg = ref.omega * t + ref.phase
    return (ref.amplitude * np.sin(arg)).sum(axis=2), (ref.amplitude * ref.omega * np.cos(arg)).sum(axis=2)


# The paper: φ_d = 5 sin(2t + 20°), θ_d = 5 cos(1.5t + 10°) = 5 sin(1.5t + 100°), ψ_d = 10 sin(4t + 40°) [deg].
PAPER_AMPLITUDE_DEG = (5.0, 5.0, 10.0)
PAPER_OMEGA = (2.0, 1.5, 4.0)
PAPER_PHASE_DEG = (20.0, 100.0, 40.0)


@dataclass(frozen=True)
class ReferenceConfig:
    """How references are drawn each episode.

    ``kind="paper"`` is the paper's fixed trajectory. ``kind="random"`` draws, per axis, ``components``
    sinusoids with frequencies uniform in ``frequency_hz``, uniform phases and random positive weights that
    sum to a peak amplitude drawn uniformly in [0.5, 1]·``amplitude_deg``; so |y_d| ≤ amplitude and
    |ẏ_d| ≤ amplitude·2π·max(frequency_hz).
    """

    kind: str = "random"
    amplitude_deg: tuple[float, float, float] = (15.0, 15.0, 30.0)
    """Peak amplitude per axis (roll, pitch, yaw) [deg] (random kind)."""
    frequency_hz: tuple[float, float] = (0.05, 0.6)
    """Range of component frequencies [Hz] (random kind)."""
    components: int = 3
    """Sinusoids per axis (random kind)."""

    def __post_init__(self) -> None:
        if self.kind not in ("paper", "random"):
            raise ValueError(f"reference kind must be 'paper' or 'random', got {self.kind!r}")
        if len(self.amplitude_deg) != 3 or any(not 0 <= a <= 80 for a in self.amplitude_deg):
            raise ValueError(f"reference amplitude_deg must be 3 values in [0, 80], got {self.amplitude_deg!r}")
        lo, hi = self.frequency_hz
        if not 0 < lo <= hi:
            raise ValueError(f"reference frequency_hz must satisfy 0 < low <= high, got {self.frequency_hz!r}")
        if self.components < 1:
            raise ValueError(f"reference components must be >= 1, got {self.components!r}")

    @property
    def n_components(self) -> int:
        return 1 if self.kind == "paper" else self.components

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One env's (amplitude, omega, phase), each (3, K)."""
        if self.kind == "paper":
            shape = (3, 1)
            return (
                np.deg2rad(PAPER_AMPLITUDE_DEG).reshape(shape),
                np.asarray(PAPER_OMEGA, dtype=float).reshape(shape),
                np.deg2rad(PAPER_PHASE_DEG).reshape(shape),
            )
        k = self.components
        weights = rng.uniform(0.2, 1.0, size=(3, k))
        peak = np.deg2rad(self.amplitude_deg)[:, None] * rng.uniform(0.5, 1.0, size=(3, 1))
        amplitude = peak * weights / weights.sum(axis=1, keepdims=True)
        omega = 2.0 * np.pi * rng.uniform(*self.frequency_hz, size=(3, k))
        phase = rng.uniform(-np.pi, np.pi, size=(3, k))
        return amplitude, omega, phase
