"""Metric functions against signals with known answers."""

import numpy as np
import pytest

from quad_attitude_env import metrics as M
from quad_attitude_env.evaluation import statistics as S


def test_sinusoid_rmse_and_max_abs():
    t = np.arange(0, 10.0, 0.001)  # whole periods of 1 Hz and 0.5 Hz
    amp = np.deg2rad([2.0, 4.0, 10.0])
    e = np.stack([amp[0] * np.sin(2 * np.pi * t), amp[1] * np.cos(np.pi * t), np.full_like(t, -amp[2])], axis=1)
    np.testing.assert_allclose(M.rmse_deg(e), [2.0 / np.sqrt(2), 4.0 / np.sqrt(2), 10.0], rtol=1e-6)
    np.testing.assert_allclose(M.max_abs_deg(e), [2.0, 4.0, 10.0], rtol=1e-6)


def test_empty_signal_gives_nan():
    assert np.all(np.isnan(M.rmse_deg(np.zeros((0, 3)))))
    assert np.isnan(M.control_effort(np.zeros((0, 3)), 0.01))


def test_step_settling_time():
    dt = 0.01
    t = dt * np.arange(1, 1001)
    e = np.zeros((1000, 3))
    e[:, 1] = 0.2 * np.exp(-t / 0.5)  # first-order decay from 0.2 rad, crosses 0.03 at t = 0.5·ln(0.2/0.03)
    ts, settled = M.settling_time(e, t, horizon=10.0)
    assert settled
    expected = 0.5 * np.log(0.2 / 0.03)
    assert expected <= ts < expected + dt + 1e-12


def test_settling_inside_from_start_and_never():
    t = 0.01 * np.arange(1, 501)
    ts, ok = M.settling_time(np.full((500, 3), 0.001), t, horizon=5.0)
    assert ok and ts == pytest.approx(0.01)
    ts, ok = M.settling_time(np.full((500, 3), 0.1), t, horizon=5.0)
    assert not ok and ts == 5.0


def test_settling_needs_dwell_and_full_episode():
    t = 0.01 * np.arange(1, 1001)
    e = np.full((1000, 3), 0.1)
    e[-50:] = 0.0  # inside only for the last 0.5 s < 1 s dwell
    assert M.settling_time(e, t, horizon=10.0) == (10.0, False)
    e[-200:] = 0.0  # last 2 s inside
    ts, ok = M.settling_time(e, t, horizon=10.0)
    assert ok and ts == pytest.approx(8.01)
    # a crashed (shorter) episode never counts as settled
    assert M.settling_time(e[:500], t[:500], horizon=10.0) == (10.0, False)


def test_settling_one_axis_outside_blocks():
    t = 0.01 * np.arange(1, 301)
    e = np.zeros((300, 3))
    e[:150, 2] = 0.05
    ts, ok = M.settling_time(e, t, horizon=3.0)
    assert ok and ts == pytest.approx(1.51)


def test_effort_and_energy():
    dt = 0.01
    tau = np.tile([0.3, 0.0, 0.4], (200, 1))  # ‖τ‖ = 0.5 N·m for 2 s
    assert M.control_effort(tau, dt) == pytest.approx(0.5)
    assert M.control_energy(tau, dt) == pytest.approx(0.25 * 2.0)


def test_envelope_and_violation_fraction():
    env = M.ANGLE_ENVELOPE
    assert env(0.0) == pytest.approx(0.1)
    assert env(1e6) == pytest.approx(0.03)
    assert env(1.0) == pytest.approx(0.07 * np.exp(-1) + 0.03)
    t = 0.01 * np.arange(1, 1001)
    e = np.zeros((1000, 3))
    assert M.envelope_violation(e, t, env) == 0.0
    e[:, 0] = 0.05  # inside while ρ(t) > 0.05, i.e. t < ln(0.07/0.02)
    frac = M.envelope_violation(e, t, env)
    expected = np.mean(t >= np.log(0.07 / 0.02))
    assert frac == pytest.approx(expected, abs=1e-3)
    assert M.envelope_violation(-e, t, env) == frac  # symmetric


def test_iqm_and_bootstrap_deterministic():
    x = np.array([0, 1, 2, 3, 4, 5, 6, 100.0])
    assert S.iqm(x) == pytest.approx(np.mean([2, 3, 4, 5]))
    a = S.bootstrap_ci(x, S.mean, seed=3)
    b = S.bootstrap_ci(x, S.mean, seed=3)
    assert a == b
    point, lo, hi = a
    assert lo <= point <= hi
    p2, lo2, hi2 = S.bootstrap_ci(x, S.iqm)
    assert lo2 <= p2 <= hi2 and hi2 < 100
    # generic statistic path agrees with the fast path
    generic = S.bootstrap_ci(x, lambda v: float(np.mean(v)), seed=1)
    np.testing.assert_allclose(generic, S.bootstrap_ci(x, S.mean, seed=1))
    assert np.isnan(S.bootstrap_ci(np.array([1.0]))[1])


def test_describe_and_paired_difference():

    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0, np.nan])
    d = S.describe(x, n_boot=200, seed=2)
    assert d["n"] == 8 and d["median"] == pytest.approx(4.5)
    assert (d["mean"], *d["mean_ci"]) == S.bootstrap_ci(x, S.mean, n_boot=200, seed=2)
    assert (d["iqm"], *d["iqm_ci"]) == S.bootstrap_ci(x, S.iqm, n_boot=200, seed=2)
    p = S.paired_difference(np.array([1.0, 2.0, 5.0, np.nan]), np.array([2.0, 2.5, 4.0, 1.0]), n_boot=200)
    assert p["n"] == 3 and p["mean_diff"] == pytest.approx(-0.5 / 3) and p["p_a_less"] == pytest.approx(2 / 3)
    assert np.isnan(S.paired_difference(np.array([np.nan]), np.array([1.0]))["p_a_less"])
