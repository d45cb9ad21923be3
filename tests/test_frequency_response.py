"""Chirp frequency response against linear systems with known Bode data."""

import numpy as np
import pytest
from scipy import signal

from quad_attitude_env.frequency_response import chirp_frequency_response
from quad_attitude_env.references import ReferenceConfig, evaluate_rows

GAIN_TOL_DB = 0.1
PHASE_TOL_DEG = 1.0


def _chirp_episode(system, duration=30.0, dt=0.002, chirp_hz=(0.2, 20.0), record_until=None):
    """time, reference (chirp kind) and the system's output per axis, recorded as the evaluation does (row k at
    (k + 1)·dt); the system starts at rest at t = 0, where the chirp starts at angle 0."""
    cfg = ReferenceConfig(kind="chirp", chirp_hz=chirp_hz, amplitude_deg=(5.0, 5.0, 10.0))
    row = cfg.sample_row(np.random.default_rng(0), duration)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    ref, _ = evaluate_rows(np.repeat(row[None], t.size, axis=0), t)
    out = np.stack([signal.lsim(system, ref[:, j], t, interp=True)[1] for j in range(3)], axis=1)
    end = t.size if record_until is None else int(round(record_until / dt)) + 1
    return t[1:end], ref[1:end], out[1:end], cfg


def test_first_order_lag_matches_the_analytic_bode():
    tau = 0.05
    time, ref, out, cfg = _chirp_episode(signal.lti([1.0], [tau, 1.0]))
    fr = chirp_frequency_response(time, ref, out, cfg.chirp_hz, 30.0)
    w = 2 * np.pi * fr.frequency_hz
    gain = -10 * np.log10(1 + (w * tau) ** 2)
    phase = -np.rad2deg(np.arctan(w * tau))
    ok = np.isfinite(fr.gain_db[:, 0])
    assert ok.sum() >= 0.75 * ok.size  # the window does not fit only at the band's low end and at f1
    assert not ok[0] and not ok[-1]
    for j in range(3):
        assert np.array_equal(np.isfinite(fr.gain_db[:, j]), ok)
        np.testing.assert_allclose(fr.gain_db[ok, j], gain[ok], atol=GAIN_TOL_DB)
        np.testing.assert_allclose(fr.phase_deg[ok, j], phase[ok], atol=PHASE_TOL_DEG)


def test_pure_delay_phase_unwraps_past_180_degrees():
    """A 40 ms transport delay: gain 0 dB, phase −360·f·0.04 [deg], beyond −180° above 12.5 Hz."""
    delay, dt = 0.04, 0.002
    time, ref, _, cfg = _chirp_episode(signal.lti([1.0], [1.0]), dt=dt)
    shift = int(round(delay / dt))
    out = np.concatenate([np.zeros((shift, 3)), ref[:-shift]])
    fr = chirp_frequency_response(time, ref, out, cfg.chirp_hz, 30.0)
    ok = np.isfinite(fr.gain_db[:, 0])
    assert fr.phase_deg[ok, 0].min() < -180.0
    np.testing.assert_allclose(fr.gain_db[ok], 0.0, atol=GAIN_TOL_DB)
    expected = -360.0 * fr.frequency_hz[ok] * delay
    np.testing.assert_allclose(fr.phase_deg[ok], np.repeat(expected[:, None], 3, axis=1), atol=PHASE_TOL_DEG)


def test_a_short_record_leaves_the_unswept_band_nan():
    """An episode that ended (crashed) at 15 s of a 30 s sweep has estimates only where its windows fit."""
    time, ref, out, cfg = _chirp_episode(signal.lti([1.0], [0.05, 1.0]), record_until=15.0)
    fr = chirp_frequency_response(time, ref, out, cfg.chirp_hz, 30.0)
    swept = 0.2 * (20.0 / 0.2) ** (15.0 / 30.0)  # 2 Hz at 15 s
    assert np.all(np.isnan(fr.gain_db[fr.frequency_hz > swept]))
    assert np.isfinite(fr.gain_db[(fr.frequency_hz > 0.6) & (fr.frequency_hz < 0.8 * swept)]).all()


def test_invalid_arguments():
    time, ref, out, cfg = _chirp_episode(signal.lti([1.0], [0.05, 1.0]), duration=2.0)
    with pytest.raises(ValueError, match="chirp_hz"):
        chirp_frequency_response(time, ref, out, (2.0, 1.0), 2.0)
    with pytest.raises(ValueError, match="reference"):
        chirp_frequency_response(time, ref[:, :2], out, cfg.chirp_hz, 2.0)


def test_resonant_discrete_loop_at_the_control_rate():
    """A second-order closed loop (ζ = 0.3, f_n = 3 Hz, 4.4 dB resonance) discretized at 100 Hz, as the env
    samples: the estimate follows H(e^{iωΔt}) through the resonance."""
    dt, duration, zeta, wn = 0.01, 60.0, 0.3, 2 * np.pi * 3.0
    num, den, _ = signal.cont2discrete(([wn**2], [1.0, 2 * zeta * wn, wn**2]), dt, method="zoh")
    cfg = ReferenceConfig(kind="chirp", chirp_hz=(0.3, 12.0), amplitude_deg=(5.0, 5.0, 10.0))
    row = cfg.sample_row(np.random.default_rng(0), duration)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    ref, _ = evaluate_rows(np.repeat(row[None], t.size, axis=0), t)
    out = signal.lfilter(num.ravel(), den, ref, axis=0)
    fr = chirp_frequency_response(t[1:], ref[1:], out[1:], cfg.chirp_hz, duration)
    _, h = signal.freqz(num.ravel(), den, worN=fr.frequency_hz, fs=1.0 / dt)
    ok = np.isfinite(fr.gain_db[:, 1])
    gain, phase = 20 * np.log10(np.abs(h[ok])), np.rad2deg(np.unwrap(np.angle(h[ok])))
    assert ok.sum() >= 0.75 * ok.size and np.nanmax(fr.gain_db[:, 1]) > 4.0
    np.testing.assert_allclose(fr.gain_db[ok, 1], gain, atol=GAIN_TOL_DB)
    np.testing.assert_allclose(fr.phase_deg[ok, 1], phase, atol=PHASE_TOL_DEG)
    # without the sweep-rate correction the resonance is biased beyond the tolerance (≈ k/(2ζ²ω) relative)
    raw = chirp_frequency_response(t[1:], ref[1:], out[1:], cfg.chirp_hz, duration, sweep_correction=False)
    assert np.abs(raw.gain_db[ok, 1] - gain).max() > 2 * GAIN_TOL_DB
