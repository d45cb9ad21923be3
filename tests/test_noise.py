"""The counter-based noise streams: statistics of the generator and the kernel's use of them.

Sizes: 512 episode keys × 2000 steps × 6 channels ≈ 6.1 M normals. At that size the standard error of a
mean is 4e-4 and of a correlation 1/√n; each statistic is checked at 5 standard errors (a false alarm about
once in 3.5 M runs), and :func:`test_statistics_catch_a_broken_generator` shows the same checks reject
generators with a known defect.
"""

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

import quad_attitude_env  # noqa: F401
from quad_attitude_env import noise
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

N_KEYS, N_STEPS = 512, 2000


@pytest.fixture(scope="module")
def z():
    keys = np.random.default_rng(0).integers(0, 2**64, size=N_KEYS, dtype=np.uint64)
    return noise.normals(keys, N_STEPS)


def check_normal_stream(z: np.ndarray) -> None:
    """Assert that ``z`` (keys, steps, channels) looks like i.i.d. N(0, 1)."""
    n = z.size
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2.0 / n)
    for c in range(z.shape[2]):  # per channel, over keys and steps
        zc = z[:, :, c]
        assert abs(zc.mean()) < 5 / np.sqrt(zc.size), c
        lag1 = np.mean(zc[:, 1:] * zc[:, :-1])
        assert abs(lag1) < 5 / np.sqrt(zc[:, 1:].size), (c, lag1)
    # independence across channels (every pair) and across envs (consecutive keys)
    flat = z.reshape(-1, z.shape[2])
    corr = np.corrcoef(flat, rowvar=False)
    off = corr[~np.eye(z.shape[2], dtype=bool)]
    assert np.abs(off).max() < 5 / np.sqrt(flat.shape[0]), np.abs(off).max()
    across = np.mean((z[1:] * z[:-1]).reshape(z.shape[0] - 1, -1), axis=1)  # correlation of env i with env i+1
    assert np.abs(across).max() < 5 / np.sqrt(z[0].size), np.abs(across).max()
    # normality: Kolmogorov–Smirnov on 1 M values and the tails (|z| > 3 has probability 0.0027)
    sample = z.reshape(-1)[:1_000_000]
    assert stats.kstest(sample, "norm").pvalue > 1e-4
    tail = np.mean(np.abs(z) > 3.0)
    p3 = 2 * stats.norm.sf(3.0)
    assert abs(tail - p3) < 5 * np.sqrt(p3 * (1 - p3) / n), tail


def test_generator_moments_correlations_and_normality(z):
    check_normal_stream(z)


def test_statistics_catch_a_broken_generator(z):
    """The checks have power: a stream with one known defect each fails them."""
    keys = np.random.default_rng(0).integers(0, 2**64, size=N_KEYS, dtype=np.uint64)
    broken = {
        "lag-1 correlated": z + 0.02 * np.roll(z, 1, axis=1),
        "channels mixed": z + 0.02 * z[:, :, ::-1],
        "variance 1 %": z * 1.005,
        "mean shift": z + 0.002,
        "uniform sum (not normal)": (np.random.default_rng(1).random((*z.shape, 4)).sum(axis=3) - 2.0) * np.sqrt(3.0),
        "consecutive keys share a stream": np.stack([noise.normals(keys[:1], N_STEPS)[0]] * 2 + [*z[2:]]),
    }
    for name, stream in broken.items():
        with pytest.raises(AssertionError):
            check_normal_stream(stream)
            print("not rejected:", name)


def test_streams_are_pure_functions_of_key_step_and_channel():
    keys = np.array([7, 2**63 + 11], dtype=np.uint64)
    full = noise.normals(keys, 50)
    np.testing.assert_array_equal(noise.normals(keys, np.array([49, 3]))[:, :, :], full[:, [49, 3]])
    np.testing.assert_array_equal(noise.normals(keys[1:], 50)[0], full[1])


def test_numba_and_numpy_generators_agree():
    pytest.importorskip("numba")
    from quad_attitude_env import jit

    def draw(keys, steps):
        out = np.empty((keys.shape[0], steps, 2 * noise.PAIRS))
        for i in range(keys.shape[0]):
            for k in range(steps):
                for p in range(noise.PAIRS):
                    out[i, k, 2 * p], out[i, k, 2 * p + 1] = noise.normal_pair(keys[i], k, p)
        return out

    draw = jit.njit(draw, cache=False)  # a cache would not see edits of noise.py

    keys = np.random.default_rng(5).integers(0, 2**64, size=20, dtype=np.uint64)
    np.testing.assert_allclose(draw(keys, 200)[:, :, : len(noise.CHANNELS)], noise.normals(keys, 200), rtol=1e-14)


@pytest.mark.parametrize("scenario", ["default", "hard"])
def test_kernel_disturbance_torque_is_sinusoid_plus_white_plus_gauss_markov_gust(scenario):
    """The torque the kernel applies equals the model written out in numpy from the same streams."""
    env = gym.make("QuadAttitude-v0", scenario=scenario)
    env.reset(seed=3)
    u = env.unwrapped
    steps = 200
    torques = np.array([env.step(np.zeros(3))[4]["disturbance_torque"] for _ in range(steps)])
    d = u.scenario.disturbances
    ep = u._episode

    def normals(name):  # each model's stream: two pairs per control step, three normals used
        with np.errstate(over="ignore"):
            stream = noise.stream_key(ep.key[0], np.uint64(noise.stream_salt(name)))
            pairs = [noise.stream_normal_pair(stream, n) for n in range(2 * steps)]
        return np.array([[*pairs[2 * k], pairs[2 * k + 1][0]] for k in range(steps)])

    white, drive = normals("sinusoid_noise"), normals("gust")
    t = np.arange(steps)[:, None] * u.dt
    amp, om, ph = ep.sinusoid[0, 0:3], ep.sinusoid[0, 3:6], ep.sinusoid[0, 6:9]
    a = np.exp(-u.dt / d.gust.tau)
    gust = np.empty((steps, 3))
    gust[0] = np.asarray(d.gust.std) * drive[0]
    for k in range(1, steps):
        gust[k] = a * gust[k - 1] + np.sqrt(1 - a * a) * np.asarray(d.gust.std) * drive[k]
    expected = amp * np.sin(om * t + ph) + np.asarray(d.sinusoid_noise.noise_std) * white + gust
    np.testing.assert_allclose(torques, expected, rtol=1e-12, atol=1e-15)


def test_kernel_sensor_error_is_bias_plus_white_noise():
    """Without latency the observation at step k shows truth + bias + the sensor stream at substep k·S."""
    from quad_attitude_env.task import OBS_SLICES

    env = gym.make("QuadAttitude-v0", disturbances={"gust": False, "sinusoid_noise": False, "latency": False})
    obs, _ = env.reset(seed=4)
    u = env.unwrapped
    sns = u.scenario.disturbances.sensor_noise
    std = np.array([sns.angle_std] * 3 + [sns.rate_std] * 3)
    w = noise.normals(u._episode.key, np.arange(30) * u.scenario.substeps)[0][:, 0:6]  # indexed by substep
    for k in range(1, 30):
        obs, *_, info = env.step(np.zeros(3))
        measured = np.concatenate((obs[OBS_SLICES["angles"]], obs[OBS_SLICES["rates"]]))
        truth = np.concatenate((info["euler"], info["rates"]))
        np.testing.assert_allclose(measured - truth, u._episode.sensor_bias[0] + std * w[k], atol=2e-6)


@pytest.mark.parametrize("scenario", ["default", "hard"])
def test_per_env_memory_is_a_few_hundred_bytes(scenario):
    venv = QuadAttitudeVectorEnv(64, scenario=scenario)
    venv.reset(seed=0)
    per_env = (venv._arrays.nbytes + venv._uniforms.nbytes) / 64
    assert per_env < 1536, per_env


def test_model_streams_are_salted_by_name_and_look_uniform_and_normal():
    keys = np.random.default_rng(3).integers(0, 2**64, size=N_KEYS, dtype=np.uint64)
    with np.errstate(over="ignore"):
        a = noise.stream_key(keys, np.uint64(noise.stream_salt("gust")))
        b = noise.stream_key(keys, np.uint64(noise.stream_salt("sinusoid_noise")))
        assert not np.any(a == b)
        u = np.stack([noise.stream_uniform(a, j) for j in range(200)], axis=1)
        z = np.stack([np.stack(noise.stream_normal_pair(a, n), axis=-1) for n in range(200)], axis=1)
    assert u.min() > 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 5 * np.sqrt(1 / 12 / u.size)
    assert stats.kstest(z.reshape(-1), "norm").pvalue > 1e-4
    assert abs(np.corrcoef(u[:, 0], z[:, 0, 0])[0, 1]) < 5 / np.sqrt(N_KEYS)  # draws and normals do not share
