"""References of every kind: known values, the packed-row formula under numpy and numba, validation."""

import dataclasses
from typing import NamedTuple

import numpy as np
import pytest

from quad_attitude_env import references as refs
from quad_attitude_env.references import KINDS, ReferenceConfig, evaluate_rows, reference_at
from quad_attitude_env.scenarios import make_scenario

T_EPISODE = 10.0
CUSTOM = {"time": (0.5, 1.0, 2.5), "angles": ((0.0, 0.0, 0.0), (0.1, 0.2, -0.1), (0.1, 0.0, 0.3))}


class _Sines(NamedTuple):
    """(N, 3, K) amplitude [rad], omega [rad/s], phase [rad] of sine rows (the test's oracle form)."""

    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray


def _sines_formula(s: _Sines, t):
    """The sum-of-sines formula written out directly: angles and rates (N, 3) at times t (N,)."""
    t = np.reshape(np.asarray(t, dtype=float), (-1, 1, 1))
    arg = s.omega * t + s.phase
    return (s.amplitude * np.sin(arg)).sum(axis=2), (s.amplitude * s.omega * np.cos(arg)).sum(axis=2)


def _sample_v0(cfg: ReferenceConfig, rng: np.random.Generator):
    """Version 0.1's draw of the random kind (the distribution sample_row documents), as an independent oracle."""
    k = cfg.components
    weights = rng.uniform(0.2, 1.0, size=(3, k))
    peak = np.deg2rad(cfg.amplitude_deg)[:, None] * rng.uniform(0.5, 1.0, size=(3, 1))
    amplitude = peak * weights / weights.sum(axis=1, keepdims=True)
    omega = 2.0 * np.pi * rng.uniform(*cfg.frequency_hz, size=(3, k))
    phase = rng.uniform(-np.pi, np.pi, size=(3, k))
    return amplitude, omega, phase


def _config(kind, **kw):
    return ReferenceConfig(kind=kind, **(CUSTOM if kind == "custom" else {}), **kw)


def _rows(cfg, n=4, seed=0, episode_seconds=T_EPISODE):
    return np.stack([cfg.sample_row(np.random.default_rng(seed + s), episode_seconds) for s in range(n)])


def _at(cfg, t, seed=0, episode_seconds=T_EPISODE):
    """Angles and rates (len(t), 3) of one env's row at the times ``t``."""
    row = cfg.sample_row(np.random.default_rng(seed), episode_seconds)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    return evaluate_rows(np.repeat(row[None], t.size, axis=0), t)


def test_paper_by_hand():
    """φ = 5 sin(2t + 20°), θ = 5 cos(1.5t + 10°), ψ = 10 sin(4t + 40°) [deg] and their derivatives."""
    angles, rates = _at(_config("paper"), [0.0, 1.0])
    d = np.deg2rad
    expected = [
        [5 * np.sin(d(20)), 5 * np.cos(d(10)), 10 * np.sin(d(40))],
        [5 * np.sin(2 + d(20)), 5 * np.cos(1.5 + d(10)), 10 * np.sin(4 + d(40))],
    ]
    expected_rates = [
        [10 * np.cos(d(20)), -7.5 * np.sin(d(10)), 40 * np.cos(d(40))],
        [10 * np.cos(2 + d(20)), -7.5 * np.sin(1.5 + d(10)), 40 * np.cos(4 + d(40))],
    ]
    np.testing.assert_allclose(angles, np.deg2rad(expected), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(rates, np.deg2rad(expected_rates), rtol=1e-13, atol=1e-15)


def _sines_of(rows):
    """The (amplitude, omega, phase) (N, 3, K) stored in sine rows."""
    k = int(rows[0, refs.H_SINES])
    sines = rows[:, refs.HEADER : refs.HEADER + 3 * k * refs.SINE_FIELDS].reshape(-1, 3, refs.SINE_FIELDS, k)
    np.testing.assert_array_equal(sines[:, :, 1], sines[:, :, 0] * sines[:, :, 2])  # the stored A·ω
    return _Sines(sines[:, :, 0], sines[:, :, 2], sines[:, :, 3])


@pytest.mark.parametrize("kind", ["paper", "random"])
def test_sine_rows_evaluate_as_the_old_formula(kind):
    """evaluate_rows equals the sum-of-sines formula on the row's own sinusoids; paper rows hold the paper's values."""
    cfg = _config(kind)
    rows = _rows(cfg, n=5)
    t = np.linspace(0.0, 9.0, 5)
    for a, b in zip(evaluate_rows(rows, t), _sines_formula(_sines_of(rows), t)):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    if kind == "paper":
        paper = (np.deg2rad(refs.PAPER_AMPLITUDE_DEG), np.asarray(refs.PAPER_OMEGA), np.deg2rad(refs.PAPER_PHASE_DEG))
        for a, b in zip(_sines_of(rows[:1]), paper):
            np.testing.assert_array_equal(a[0, :, 0], b)


def test_random_rows_have_the_distribution_of_sample():
    """Two-sample KS tests: sample_row's component amplitudes, peak sums, frequencies and phases are distributed
    as version 0.1's sampler (different draws, same distribution), and respect the documented bounds."""
    from scipy.stats import ks_2samp

    cfg = ReferenceConfig()
    n = 2000
    new = _sines_of(_rows(cfg, n=n, seed=10_000))
    old = [_sample_v0(cfg, np.random.default_rng(s)) for s in range(n)]
    old = _Sines(*(np.stack(parts) for parts in zip(*old)))
    for name, a, b in (
        ("amplitude", new.amplitude[:, 0, 1], old.amplitude[:, 0, 1]),
        ("peak", new.amplitude[:, 2].sum(axis=1), old.amplitude[:, 2].sum(axis=1)),
        ("omega", new.omega[:, 1, 0], old.omega[:, 1, 0]),
        ("phase", new.phase[:, 0, 2], old.phase[:, 0, 2]),
    ):
        assert ks_2samp(a, b).pvalue > 1e-3, name
    peak = new.amplitude.sum(axis=2) / np.deg2rad(cfg.amplitude_deg)
    assert peak.min() >= 0.5 and peak.max() <= 1.0 + 1e-12
    assert np.all((new.omega >= 2 * np.pi * 0.05) & (new.omega <= 2 * np.pi * 0.6))
    assert np.all(np.abs(new.phase) <= np.pi)
    # a wrong distribution fails: frequencies drawn over a band twice as wide
    wide = _sines_of(_rows(ReferenceConfig(frequency_hz=(0.05, 1.2)), n=n))
    assert ks_2samp(wide.omega[:, 1, 0], old.omega[:, 1, 0]).pvalue < 1e-6


def test_custom_interpolates_holds_and_slopes():
    cfg = _config("custom")
    t = np.array([0.0, 0.5, 0.75, 1.0, 1.75, 2.5, 4.0])
    angles, rates = _at(cfg, t)
    expected = [
        [0.0, 0.0, 0.0],  # before the table: the first value
        [0.0, 0.0, 0.0],
        [0.05, 0.1, -0.05],
        [0.1, 0.2, -0.1],
        [0.1, 0.1, 0.1],
        [0.1, 0.0, 0.3],
        [0.1, 0.0, 0.3],  # past the table: the last value
    ]
    slope1, slope2 = np.array([0.2, 0.4, -0.2]), np.array([0.0, -0.2 / 1.5, 0.4 / 1.5])
    expected_rates = [np.zeros(3), slope1, slope1, slope2, slope2, np.zeros(3), np.zeros(3)]
    np.testing.assert_allclose(angles, expected, atol=1e-15)
    np.testing.assert_allclose(rates, expected_rates, atol=1e-15)


def test_custom_from_arrays_through_make_scenario_is_hashable():
    t = np.linspace(0.0, 5.0, 11)
    a = np.stack([0.1 * np.sin(t), 0.05 * t, np.zeros_like(t)], axis=1)
    sc = make_scenario("default", reference={"kind": "custom", "time": t, "angles": a})
    cfg = sc.reference
    assert cfg.time == tuple(t.tolist()) and np.array_equal(np.asarray(cfg.angles), a)  # exact: stored as given
    hash(cfg)
    assert dataclasses.asdict(cfg)["angles"][3] == tuple(a[3])  # exact: the stored copy of the same floats
    assert cfg.packed_width(T_EPISODE) == refs.HEADER + 3 * 16 * refs.KNOT_FIELDS  # 11 knots padded to 16
    angles, _ = _at(cfg, t)
    np.testing.assert_allclose(angles, a, atol=1e-15)


def test_steps_are_piecewise_constant_within_amplitude():
    cfg = _config("steps", amplitude_deg=(10.0, 20.0, 5.0), hold_s=(0.3, 1.0), doublet_probability=0.5)
    dt = 0.001
    t = np.arange(0.0, T_EPISODE, dt)
    amp = np.deg2rad(cfg.amplitude_deg)
    saw_doublet = False
    for seed in range(10):
        angles, rates = _at(cfg, t, seed=seed)
        assert np.all(rates == 0.0)
        for j in range(3):
            y = angles[:, j]
            jumps = np.flatnonzero(np.diff(y) != 0) + 1
            levels = y[np.concatenate([[0], jumps])]
            assert levels[0] == 0.0
            assert np.all(np.abs(levels) <= amp[j] + 1e-15)
            assert np.all(np.abs(levels[1:]) >= 0.2 * amp[j] - 1e-15)
            assert np.all(np.sign(levels[2:]) == -np.sign(levels[1:-1]))  # levels alternate in sign
            holds = np.diff(t[jumps])
            assert holds.size >= 5 and np.all(holds >= 0.3 - dt) and np.all(holds <= 1.0 + dt)
            pairs = np.isclose(np.abs(levels[2:]), np.abs(levels[1:-1]), rtol=0, atol=1e-15)
            saw_doublet |= bool(pairs.any())
    assert saw_doublet


def test_chirp_instantaneous_frequency_at_start_and_end():
    """The log sweep's half-periods between zero crossings give f0 at the start and f1 at the end."""
    f0, f1, duration = 1.0, 10.0, 20.0
    cfg = _config("chirp", chirp_hz=(f0, f1), amplitude_deg=(5.0, 10.0, 20.0))
    t = np.arange(0.0, duration, 1e-4)
    angles, rates = _at(cfg, t, episode_seconds=duration)
    np.testing.assert_allclose(np.abs(angles).max(axis=0), np.deg2rad(cfg.amplitude_deg), rtol=1e-6)
    np.testing.assert_allclose(rates[0], np.deg2rad(cfg.amplitude_deg) * 2 * np.pi * f0, rtol=1e-12)
    y = angles[:, 0]
    crossings = t[np.flatnonzero(np.sign(y[1:]) != np.sign(y[:-1])) + 1]
    crossings = np.concatenate([[0.0], crossings[crossings > 1e-3]])
    first = 1.0 / (2.0 * (crossings[1] - crossings[0]))
    last = 1.0 / (2.0 * (crossings[-1] - crossings[-2]))
    assert first == pytest.approx(f0, rel=0.05)
    assert last == pytest.approx(f1, rel=0.02)
    phase, freq = refs.chirp_phase(t, f0, f1, duration)
    np.testing.assert_allclose(freq[[0, -1]], [f0, f1 * np.exp(-np.log(f1 / f0) * 1e-4 / duration)], rtol=1e-12)
    np.testing.assert_allclose(y, np.deg2rad(5.0) * np.sin(phase), atol=1e-12)


@pytest.mark.parametrize("kind", ["random", "chirp", "custom", "paper"])
def test_rates_are_the_derivative_of_the_angles(kind):
    cfg = _config(kind, chirp_hz=(0.2, 3.0))
    h = 1e-6
    t = np.linspace(0.1, 9.9, 37)  # avoid custom's knots
    t = t[np.all(np.abs(t[:, None] - np.array(CUSTOM["time"])[None]) > 1e-3, axis=1)]
    _, rates = _at(cfg, t)
    up, _ = _at(cfg, t + h)
    down, _ = _at(cfg, t - h)
    np.testing.assert_allclose(rates, (up - down) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("kind", KINDS)
def test_numpy_scalar_and_vector_forms_agree(kind):
    cfg = _config(kind)
    rows = np.concatenate([np.full((6, 3), 7.0), _rows(cfg, n=6)], axis=1)  # the reference at base 3
    t = np.linspace(-0.5, 12.0, 6)
    angles, rates = reference_at(np.arange(6), rows, 3, t)
    same_time = reference_at(np.arange(6), rows, 3, 1.5)  # index array with a scalar time
    for i in range(6):
        a, r = reference_at(i, rows, 3, float(t[i]))
        assert np.array_equal(np.array(a, dtype=float), np.array([x[i] for x in angles]))
        assert np.array_equal(np.array(r, dtype=float), np.array([x[i] for x in rates]))
        a, r = reference_at(i, rows, 3, 1.5)
        assert np.array_equal(np.array(a + r, dtype=float), np.array([x[i] for x in same_time[0] + same_time[1]]))


@pytest.fixture(scope="module")
def numba_driver():
    pytest.importorskip("numba")
    import numba

    from quad_attitude_env import models

    models.drivers("numba")  # registers select's scalar form and every jit.JITABLE helper

    @numba.njit
    def drive(rows, base, t, out_angles, out_rates):
        for i in range(rows.shape[0]):
            a, r = reference_at(i, rows, base, t[i])
            for j in range(3):
                out_angles[i, j] = a[j]
                out_rates[i, j] = r[j]

    return drive


@pytest.mark.parametrize("kind", KINDS)
def test_numba_equals_numpy(kind, numba_driver):
    cfg = _config(kind)
    n = 200
    rows = np.concatenate([np.zeros((n, 5)), _rows(cfg, n=n)], axis=1)
    t = np.linspace(-1.0, 12.0, n)
    angles, rates = np.empty((n, 3)), np.empty((n, 3))
    numba_driver(rows, 5, t, angles, rates)
    expected = evaluate_rows(rows[:, 5:], t)
    np.testing.assert_allclose(angles, expected[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(rates, expected[1], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kind", KINDS)
def test_sample_row_is_reproducible_and_sized(kind):
    cfg = _config(kind)
    a = cfg.sample_row(np.random.default_rng(42), T_EPISODE)
    b = cfg.sample_row(np.random.default_rng(42), T_EPISODE)
    assert a.dtype == np.float64 and a.shape == (cfg.packed_width(T_EPISODE),) and a[refs.H_WIDTH] == a.size
    assert np.array_equal(a, b)
    assert a[refs.H_KIND] == KINDS.index(kind)
    if kind in ("random", "steps"):
        assert not np.array_equal(a, cfg.sample_row(np.random.default_rng(43), T_EPISODE))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("components", [3, 9])
def test_rows_drawn_in_a_batch_equal_rows_drawn_one_by_one(kind, components):
    """``sample_rows`` (the vector env's resets) gives each row exactly what ``sample_row`` gives it alone (the
    single env's reset), and leaves every generator where ``sample_row`` leaves it."""
    cfg = _config(kind, components=components)
    seeds = [3, 1, 4, 1, 5, 9, 2]
    batch = [np.random.default_rng(s) for s in seeds]
    alone = [np.random.default_rng(s) for s in seeds]
    rows = cfg.sample_rows(batch, T_EPISODE)
    assert rows.shape == (len(seeds), cfg.packed_width(T_EPISODE))
    for row, rng in zip(rows, alone):
        assert np.array_equal(row, cfg.sample_row(rng, T_EPISODE))
    assert [g.random() for g in batch] == [g.random() for g in alone]
    out = np.full((len(seeds) + 2, rows.shape[1] + 2), -7.0)  # into a view of a larger array, as resets write
    view = out[1:-1, 1:-1]
    assert cfg.sample_rows([np.random.default_rng(s) for s in seeds], T_EPISODE, view) is view
    assert np.array_equal(view, rows)
    assert (out[[0, -1]] == -7.0).all() and (out[:, [0, -1]] == -7.0).all()


@pytest.mark.parametrize("components", [3, 9])
def test_random_mapping_is_the_same_compiled_as_scalars_and_columns(components):
    """The random kind's uniforms-to-sines mapping gives the same bits compiled, on numpy scalars (one row) and
    on numpy columns (many); at 3 components also those of the closed numpy formula it replaced (the published
    episodes' draws)."""
    cfg = _config("random", components=components)
    scale, offset = cfg._uniform_maps()
    k, m = components, 6
    u = np.random.default_rng(0).random((m, 3, 3 * k + 1))
    compiled, columns, scalars = (np.full((m, 3, 4 * k), np.nan) for _ in range(3))
    pytest.importorskip("numba")
    from quad_attitude_env.jit import njit

    njit(refs._random_sines_rows, cache=False)(u, scale, offset, compiled)
    refs._random_sines(np.arange(m), u, scale, offset, columns)
    for j in range(m):
        refs._random_sines(j, u, scale, offset, scalars)
    assert np.array_equal(compiled, columns) and np.array_equal(compiled, scalars)
    if components == 3:
        v = u * scale + offset
        amplitude = v[..., :k] * (v[..., k] / v[..., :k].sum(axis=-1))[..., None]
        closed = np.concatenate([amplitude, amplitude * v[..., k + 1 : 2 * k + 1], v[..., k + 1 :]], axis=-1)
        assert np.array_equal(compiled, closed)


def test_sample_row_draws_a_fixed_amount():
    """A steps row draws the same number of variates whatever the values (the next draw is the same)."""
    cfg = _config("steps")
    follow = []
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        cfg.sample_row(rng, T_EPISODE)
        ref = np.random.default_rng(seed)
        ref.random((3, cfg._counts(T_EPISODE)[2], 4))
        follow.append(rng.random() == ref.random())
    assert all(follow)


def test_evaluate_rows_rejects_mixed_layouts():
    rows_a = _rows(_config("random"), n=1)
    rows_b = _rows(_config("random", components=2), n=1)
    rows_b = np.pad(rows_b, ((0, 0), (0, rows_a.shape[1] - rows_b.shape[1])))
    with pytest.raises(ValueError, match="layout"):
        evaluate_rows(np.concatenate([rows_a, rows_b]), 0.0)


def test_with_bandwidth_scales_the_upper_frequencies():
    cfg = ReferenceConfig(frequency_hz=(0.1, 0.6), chirp_hz=(0.2, 4.0))
    wide = cfg.with_bandwidth(2.0)
    assert wide.frequency_hz == (0.1, 1.2) and wide.chirp_hz == (0.2, 8.0)
    narrow = cfg.with_bandwidth(0.1)
    assert narrow.frequency_hz == pytest.approx((0.06, 0.06)) and narrow.chirp_hz == pytest.approx((0.2, 0.4))
    with pytest.raises(ValueError, match="scale"):
        cfg.with_bandwidth(0.0)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"kind": "sawtooth"}, "kind"),
        ({"amplitude_deg": (10.0, 10.0)}, "amplitude_deg"),
        ({"amplitude_deg": (10.0, 10.0, 95.0)}, "amplitude_deg"),
        ({"frequency_hz": (0.0, 1.0)}, "frequency_hz"),
        ({"frequency_hz": (2.0, 1.0)}, "frequency_hz"),
        ({"frequency_hz": (0.1, np.inf)}, "frequency_hz"),
        ({"components": 0}, "components"),
        ({"kind": "chirp", "chirp_hz": (1.0, 1.0)}, "chirp_hz"),
        ({"kind": "chirp", "chirp_hz": (-1.0, 1.0)}, "chirp_hz"),
        ({"kind": "steps", "hold_s": (0.0, 1.0)}, "hold_s"),
        ({"kind": "steps", "hold_s": (2.0, 1.0)}, "hold_s"),
        ({"kind": "steps", "hold_s": (1.0,)}, "hold_s"),
        ({"kind": "steps", "doublet_probability": 1.5}, "doublet_probability"),
        ({"kind": "custom"}, "time"),
        ({"kind": "custom", "time": [[0.0, 1.0]], "angles": [[0, 0, 0], [0, 0, 0]]}, "time"),
        ({"kind": "custom", "time": [0.0, 1.0], "angles": [[0, 0], [0, 0]]}, "angles"),
        ({"kind": "custom", "time": [0.0, 1.0], "angles": [[0, 0, 0]]}, "angles"),
        ({"kind": "custom", "time": [0.0, 1.0, 1.0], "angles": np.zeros((3, 3))}, "strictly increasing"),
        ({"kind": "custom", "time": [0.0, 2.0, 1.0], "angles": np.zeros((3, 3))}, "strictly increasing"),
        ({"kind": "custom", "time": [0.0, np.nan], "angles": np.zeros((2, 3))}, "time must be finite"),
        ({"kind": "custom", "time": [0.0, 1.0], "angles": [[0, 0, 0], [0, np.inf, 0]]}, "angles must be finite"),
        ({"kind": "random", "time": [0.0, 1.0], "angles": np.zeros((2, 3))}, "custom"),
    ],
)
def test_validation_names_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        ReferenceConfig(**overrides)


def test_unknown_kind_lists_the_valid_kinds():
    with pytest.raises(ValueError) as err:
        make_scenario("default", reference={"kind": "sawtooth"})
    assert all(kind in str(err.value) for kind in KINDS)


def test_steps_capacity_and_episode_seconds_validated():
    with pytest.raises(ValueError, match="hold_s"):
        _config("steps", hold_s=(0.001, 0.01)).packed_width(100.0)
    with pytest.raises(ValueError, match="episode_seconds"):
        _config("chirp").sample_row(np.random.default_rng(0), 0.0)


@pytest.mark.parametrize("kind", KINDS)
def test_config_round_trips_through_json(kind):
    """asdict → JSON → ReferenceConfig(**data) gives an equal, equally hashed config (lists become tuples)."""
    import json

    cfg = _config(kind)
    data = json.loads(json.dumps(dataclasses.asdict(cfg)))
    again = ReferenceConfig(**data)
    assert again == cfg and hash(again) == hash(cfg)


def test_mix_row_evaluates_as_the_chosen_kind():
    """A mix row is the row of the kind its first uniform picks (drawn by the same stream after that uniform),
    at every time, exactly; all three kinds occur."""
    cfg = _config("mix")
    t = np.linspace(-0.5, 11.0, 47)
    seen = set()
    for seed in range(12):
        row = cfg.sample_row(np.random.default_rng(seed), T_EPISODE)
        rng = np.random.default_rng(seed)
        chosen = cfg.mix_kinds[int(rng.random() * len(cfg.mix_kinds))]
        subs = {kind: _config(kind).sample_row(rng, T_EPISODE) for kind in cfg.mix_kinds}
        seen.add(chosen)
        got = evaluate_rows(np.repeat(row[None], t.size, axis=0), t)
        expected = evaluate_rows(np.repeat(subs[chosen][None], t.size, axis=0), t)
        assert np.array_equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])
    assert seen == set(refs.MIXABLE)


def test_mix_of_one_kind_and_validation():
    only_chirp = _config("mix", mix_kinds=("chirp",))
    assert only_chirp.packed_width(T_EPISODE) == _config("chirp").packed_width(T_EPISODE)
    for bad in [(), ("random", "random"), ("paper",)]:
        with pytest.raises(ValueError, match="mix_kinds"):
            _config("mix", mix_kinds=bad)
