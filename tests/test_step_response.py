"""Step-response metrics against responses with known rise, settling and overshoot."""

import numpy as np
import pytest
from scipy.optimize import brentq

from quad_attitude_env.references import ReferenceConfig, evaluate_rows
from quad_attitude_env.step_response import find_steps, step_metric_columns, step_response_metrics

DT = 0.001


def _record(levels, hold, response):
    """time (T,), reference (T, 3) and angles (T, 3) of a reference stepping through ``levels`` (each held ``hold``
    seconds, the same on every axis) and an output that follows each step as ``r0 + (r1 − r0)·response(τ)``
    from the step's first sample (τ = 0); row k is at time (k + 1)·DT, as the evaluation records."""
    n = int(round(hold / DT))
    time = (np.arange(n * len(levels)) + 1) * DT
    ref = np.repeat(np.asarray(levels, dtype=float), n)
    out = np.full_like(ref, levels[0])
    for s in range(1, len(levels)):
        tau = np.arange(n) * DT
        out[s * n : (s + 1) * n] = levels[s - 1] + (levels[s] - levels[s - 1]) * response(tau)
    scale = np.array([1.0, 0.5, -2.0])  # per-axis step sizes, the yaw steps in the other direction
    return time, ref[:, None] * scale, out[:, None] * scale


def test_first_order_lag():
    """y = 1 − e^{−t/τ}: rise time τ·ln 9, no overshoot, 2 % settling τ·ln 50."""
    tau = 0.05
    time, ref, angles = _record([0.0, 0.2, -0.1, 0.3], 1.0, lambda t: 1.0 - np.exp(-t / tau))
    m = step_response_metrics(time, ref, angles)
    for axis in ("roll", "pitch", "yaw"):
        assert m[f"step_count_{axis}"] == 3
        assert m[f"step_overshoot_{axis}_pct"] == 0.0
        # linear interpolation between 1 ms samples of an exponential: error < (DT/τ)²·τ
        assert m[f"step_rise_{axis}_s"] == pytest.approx(tau * np.log(9.0), abs=2e-5)
        assert m[f"step_settling_{axis}_s"] == pytest.approx(tau * np.log(50.0), abs=2e-5)
        assert m[f"step_unreached_{axis}"] == 0 and m[f"step_unsettled_{axis}"] == 0
    assert tuple(m) == step_metric_columns()


def test_second_order_underdamped():
    """Overshoot exp(−ζπ/√(1−ζ²)); rise time from the analytic response's 10 % and 90 % crossings."""
    zeta, wn = 0.3, 20.0
    wd = wn * np.sqrt(1 - zeta**2)

    def response(t):
        return 1.0 - np.exp(-zeta * wn * t) / np.sqrt(1 - zeta**2) * np.sin(wd * t + np.arccos(zeta))

    time, ref, angles = _record([0.0, 0.3, 0.1], 2.0, response)
    m = step_response_metrics(time, ref, angles)
    t_peak = np.pi / wd
    rise = brentq(lambda t: response(t) - 0.9, 0.0, t_peak) - brentq(lambda t: response(t) - 0.1, 0.0, t_peak)
    overshoot = 100.0 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    for axis in ("roll", "pitch", "yaw"):
        assert m[f"step_overshoot_{axis}_pct"] == pytest.approx(overshoot, abs=0.01)
        assert m[f"step_rise_{axis}_s"] == pytest.approx(rise, abs=1e-5)
        # the 2 % band is last left near the envelope's crossing, e^{−ζωn t}/√(1−ζ²) = 0.02
        envelope = np.log(1.0 / (0.02 * np.sqrt(1 - zeta**2))) / (zeta * wn)
        assert abs(m[f"step_settling_{axis}_s"] - envelope) < np.pi / wd


def test_unreached_and_unsettled_are_nan_and_counted():
    """A response that stops at 85 % never reaches 90 % (rise NaN) nor settles (settling NaN)."""
    time, ref, angles = _record([0.0, 0.2, 0.0], 0.5, lambda t: 0.85 * (1.0 - np.exp(-t / 0.02)))
    m = step_response_metrics(time, ref, angles)
    assert m["step_count_roll"] == 2 and m["step_unreached_roll"] == 2 and m["step_unsettled_roll"] == 2
    assert np.isnan(m["step_rise_roll_s"]) and np.isnan(m["step_settling_roll_s"])
    assert m["step_overshoot_roll_pct"] == 0.0


def test_no_steps_in_sines_or_chirps_gives_nan():
    for kind in ("random", "chirp", "paper"):
        cfg = ReferenceConfig(kind=kind)
        row = cfg.sample_row(np.random.default_rng(3), 10.0)
        time = np.arange(1, 1001) * 0.01
        ref, _ = evaluate_rows(np.repeat(row[None], time.size, axis=0), time)
        m = step_response_metrics(time, ref, ref)
        assert all(np.isnan(m[c]) for c in m if c.endswith(("_pct", "_s"))), kind
        assert m["step_count_roll"] == 0


def test_steps_kind_is_detected_with_its_holds():
    """Every jump of a steps reference sampled at 100 Hz is found, with the hold up to the next jump."""
    cfg = ReferenceConfig(kind="steps", hold_s=(0.3, 0.8))
    row = cfg.sample_row(np.random.default_rng(5), 10.0)
    time = np.arange(1, 1001) * 0.01
    ref, _ = evaluate_rows(np.repeat(row[None], time.size, axis=0), time)
    for j in range(3):
        jumps = np.flatnonzero(np.diff(ref[:, j]) != 0) + 1
        steps = find_steps(ref[:, j])
        assert [k for k, _ in steps] == jumps.tolist()
        assert [end for _, end in steps] == [*jumps[1:].tolist(), time.size]


def test_find_steps_follows_its_definition_on_mixed_signals():
    """Jumps right after jumps, one-sample holds, ramps and flat stretches: the steps found are exactly the jumps
    whose previous sample is a hold's and whose own hold lasts ≥ 2 samples (the docstring's definition, written
    as a loop over the jumps)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        pieces = [np.full(int(rng.integers(1, 5)), rng.normal()) for _ in range(20)]
        pieces += [np.linspace(0.0, 1.0, int(rng.integers(1, 4)))]
        r = np.concatenate([pieces[i] for i in rng.permutation(len(pieces))])
        jumps = [k for k in range(1, r.size) if abs(r[k] - r[k - 1]) > 1e-9]
        expected = []
        for n, k in enumerate(jumps):
            end = jumps[n + 1] if n + 1 < len(jumps) else r.size
            if (n == 0 or jumps[n - 1] < k - 1) and end - k >= 2:
                expected.append((k, end))
        assert find_steps(r) == expected
    assert find_steps(np.zeros(10)) == [] and find_steps(np.arange(10.0)) == []


def test_wrapped_yaw_near_pi():
    """A yaw step to 179° followed by an angle wrapped to −179° counts as 2° past the level (overshoot)."""
    time = (np.arange(2000) + 1) * DT
    ref = np.zeros((2000, 3))
    ref[1000:, 2] = np.deg2rad(179.0)
    angles = ref.copy()
    angles[1500:, 2] = np.deg2rad(-179.0)
    angles[1501:, 2] = np.deg2rad(179.0)
    m = step_response_metrics(time, ref, angles)
    assert m["step_overshoot_yaw_pct"] == pytest.approx(100 * 2.0 / 179.0)


def test_shape_errors():
    with pytest.raises(ValueError, match="reference"):
        step_response_metrics(np.zeros(5), np.zeros((5, 2)), np.zeros((5, 3)))


def test_episode_metrics_carry_the_step_columns():
    """episodes.csv rows have every step column: finite for a policy tracking a steps reference, NaN on sines."""
    from quad_attitude_env.columns import EPISODE_COLUMNS
    from quad_attitude_env.evaluation import evaluate

    steps = evaluate(["pid"], "default", seeds=[0], reference={"kind": "steps"}, episode_seconds=4.0).rows[0]
    sines = evaluate(["pid"], "default", seeds=[0], episode_seconds=1.0).rows[0]
    for row in (steps, sines):
        assert set(row) == set(EPISODE_COLUMNS)
    assert steps["step_count_roll"] >= 1 and np.isfinite(steps["step_rise_roll_s"])
    assert sines["step_count_roll"] == 0 and np.isnan(sines["step_overshoot_roll_pct"])
