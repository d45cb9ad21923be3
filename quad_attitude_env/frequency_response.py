"""Closed-loop tracking frequency response (Bode data) from one chirp episode.

Method: sliding-window least squares at the chirp's instantaneous frequency. The chirp reference of every axis
is ``A·sin φ(t)`` with the known logarithmic sweep phase φ (:func:`quad_attitude_env.references.chirp_phase`).
For each analysis frequency f (log-spaced over the swept band) the window is ``cycles / f`` seconds centred on
the instant t_f the sweep passes f (symmetric in time is symmetric in log-frequency for a log sweep, so a
response that varies smoothly with log f is averaged to its value at f). In that window the reference and the
true angle of each axis are fitted by weighted least squares (Hann weights over the window, which reduce the
bias from the response's variation across it) on ``[sin φ, cos φ, 1, t − t_f]`` (the constant and the trend
absorb offsets and slow drift); a fit ``a·sin φ + b·cos φ`` has the phasor ``a + i·b``, and the estimate
is ``H(f) = phasor(angle) / phasor(reference)``: gain ``20·log10|H|`` [dB], phase ``∠H`` [deg] (negative = lag),
unwrapped along frequency.

Why this and not Welch's ``S_yr/S_rr``: a log sweep spends equal time per decade, so its low frequencies get
few, long periods; Welch's fixed segments give a linear frequency grid that cannot resolve them, while a window
of a fixed number of periods adapts to the frequency (constant relative resolution, as a Bode plot wants)
and fits against the exact sweep phase, so the reference's own leakage does not enter. The estimate assumes the
sweep is slow against the loop's dynamics (quasi-stationary); a point is NaN where its window is not wholly
inside the record (an early crash, or the band's low end, where ``cycles / f`` seconds do not fit around t_f) or
where the frequency is above a quarter of the sampling rate.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .references import chirp_phase


class FrequencyResponse(NamedTuple):
    """Bode data of one episode."""

    frequency_hz: np.ndarray
    """(M,) analysis frequencies [Hz]."""
    gain_db: np.ndarray
    """(M, 3) tracking gain |angle/reference| [dB] per axis (roll, pitch, yaw); NaN where not estimable."""
    phase_deg: np.ndarray
    """(M, 3) tracking phase ∠(angle/reference) [deg] per axis, unwrapped along frequency; NaN where not
    estimable."""


def chirp_frequency_response(
    time: np.ndarray,
    reference: np.ndarray,
    angles: np.ndarray,
    chirp_hz: tuple[float, float],
    episode_seconds: float,
    points: int = 40,
    cycles: float = 4.0,
) -> FrequencyResponse:
    """Closed-loop tracking gain and phase against frequency of a chirp episode (method in the module docstring).

    ``time`` (T,) [s] and ``reference``, true ``angles`` (T, 3) [rad] as recorded by the evaluation;
    ``chirp_hz`` = (f0, f1) [Hz] and ``episode_seconds`` [s] are the sweep's (the scenario's
    ``reference.chirp_hz`` and the episode's time limit, not the possibly shorter record); ``points`` analysis
    frequencies log-spaced over [f0, f1]; each window lasts ``cycles`` periods of its frequency."""
    time = np.asarray(time, dtype=float)
    reference = np.asarray(reference, dtype=float)
    angles = np.asarray(angles, dtype=float)
    if time.ndim != 1 or time.size < 2 or reference.shape != (time.size, 3) or angles.shape != (time.size, 3):
        raise ValueError(
            f"time must be (T,) with T >= 2, reference and angles (T, 3); got {time.shape}, {reference.shape}, "
            f"{angles.shape}"
        )
    f0, f1 = (float(f) for f in chirp_hz)
    if not 0 < f0 < f1:
        raise ValueError(f"chirp_hz must satisfy 0 < f0 < f1, got {chirp_hz!r}")
    if not episode_seconds > 0:
        raise ValueError(f"episode_seconds must be > 0, got {episode_seconds!r}")
    if points < 1 or not cycles > 0:
        raise ValueError(f"points must be >= 1 and cycles > 0, got points={points!r}, cycles={cycles!r}")

    phase, _ = chirp_phase(time, f0, f1, episode_seconds)
    k = np.log(f1 / f0) / episode_seconds
    # the true angle continued across ±π from the reference, so yaw near the wrap fits as one signal
    output = reference - (np.pi - np.mod(np.pi - (reference - angles), 2.0 * np.pi))
    freqs = np.geomspace(f0, f1, points)
    nyquist_quarter = 0.25 / float(np.median(np.diff(time)))
    h = np.full((points, 3), np.nan, dtype=complex)
    for m, f in enumerate(freqs):
        t_f = np.log(f / f0) / k
        lo, hi = t_f - 0.5 * cycles / f, t_f + 0.5 * cycles / f
        if f > nyquist_quarter or lo < time[0] or hi > time[-1]:
            continue
        w = (time >= lo) & (time <= hi)
        taper = np.sqrt(0.5 + 0.5 * np.cos(2.0 * np.pi * (time[w] - t_f) * f / cycles))[:, None]  # √Hann
        basis = np.stack([np.sin(phase[w]), np.cos(phase[w]), np.ones(w.sum()), time[w] - t_f], axis=1)
        data = np.concatenate([reference[w], output[w]], axis=1)
        coef = np.linalg.lstsq(taper * basis, taper * data, rcond=None)[0]
        phasor = coef[0] + 1j * coef[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            h[m] = phasor[3:] / phasor[:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = 20.0 * np.log10(np.abs(h))
    phase_deg = np.full((points, 3), np.nan)
    for j in range(3):
        ok = np.isfinite(h[:, j])
        phase_deg[ok, j] = np.rad2deg(np.unwrap(np.angle(h[ok, j])))
    return FrequencyResponse(freqs, gain, phase_deg)
