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

Sweep-rate correction: to first order in the sweep rate, a linear system driven by ``sin φ(t)`` responds with
``Im{e^{iφ} [H(ω) − (i/2)·ω̇·H''(ω)]}`` (expand φ(t − s) to second order in the convolution), ``ω̇ = k·ω`` for
the log sweep. The bias matters at a lightly damped resonance (≈ k/(2ζ²ω) relative) and falls as 1/T with the
sweep duration T; with ``sweep_correction`` the second derivative is taken by finite differences of the estimates
in ln ω and the term added back. It amplifies estimate noise most at low frequency, where the term is smallest.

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
    points: int = 60,
    cycles: float = 4.0,
    sweep_correction: bool = True,
) -> FrequencyResponse:
    """Closed-loop tracking gain and phase against frequency of a chirp episode (method in the module docstring).

    ``time`` (T,) [s] and ``reference``, true ``angles`` (T, 3) [rad] as recorded by the evaluation;
    ``chirp_hz`` = (f0, f1) [Hz] and ``episode_seconds`` [s] are the sweep's (the scenario's
    ``reference.chirp_hz`` and the episode's time limit, not the possibly shorter record); ``points`` analysis
    frequencies log-spaced over [f0, f1]; each window lasts ``cycles`` periods of its frequency;
    ``sweep_correction`` removes the first-order sweep-rate bias (module docstring)."""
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
    if sweep_correction:
        h = _sweep_rate_corrected(h, 2.0 * np.pi * freqs, k)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = 20.0 * np.log10(np.abs(h))
    phase_deg = np.full((points, 3), np.nan)
    for j in range(3):
        ok = np.isfinite(h[:, j])
        phase_deg[ok, j] = np.rad2deg(np.unwrap(np.angle(h[ok, j])))
    return FrequencyResponse(freqs, gain, phase_deg)


def _sweep_rate_corrected(h: np.ndarray, omega: np.ndarray, k: float) -> np.ndarray:
    """``h + (i/2)·ω̇·∂²h/∂ω²`` with ``ω̇ = k·ω`` on the log-spaced grid ``omega`` [rad/s], per column of ``h``
    (M, 3), over each run of at least three finite points: central differences in ln ω at the run's interior
    points, the neighbouring interior point's term at its two ends."""
    out = h.copy()
    du = np.log(omega[1] / omega[0]) if omega.size > 1 else 1.0
    for j in range(h.shape[1]):
        finite = np.isfinite(h[:, j])
        edges = np.flatnonzero(np.diff(np.concatenate([[0], finite.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2]):
            if stop - start < 3:
                continue
            run, w = h[start:stop, j], omega[start + 1 : stop - 1]
            d1 = (run[2:] - run[:-2]) / (2.0 * du)
            d2 = (run[2:] - 2.0 * run[1:-1] + run[:-2]) / du**2
            term = 0.5j * k * w * (d2 - d1) / w**2
            out[start:stop, j] = run + np.concatenate([term[:1], term, term[-1:]])
    return out
