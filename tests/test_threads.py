"""The vector env on several threads: bit-identical results whatever the thread count, and the option's checks."""

import os

import numpy as np
import pytest

from quad_attitude_env import jit
from quad_attitude_env.task import THREAD_ROWS
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

pytestmark = pytest.mark.skipif(not jit.numba_available(), reason="numba not installed")


def _rollout(num_threads, n=THREAD_ROWS + 7, steps=120, scenario="hard"):
    """Observations, rewards and flags of ``n`` envs under aggressive random actions (so some tilt and
    autoreset, and the resets of many rows also go through the threaded start)."""
    env = QuadAttitudeVectorEnv(n, scenario=scenario, num_threads=num_threads, autoreset_mode="SAME_STEP")
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(2)
    rows = [obs]
    for t in range(steps):
        scale = 0.3 if t % 40 < 30 else 3.0
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-scale, scale, (n, 3)))
        rows += [obs, reward, terminated, truncated, info["rotor_rpm"].copy()]
    obs, _ = env.reset(seed=9)  # every row again: the threaded start
    return [*rows, obs, env._arrays.x.copy(), env._arrays.z.copy()], int(np.sum(rows[3::5]))


def test_results_are_bit_identical_whatever_the_thread_count():
    one, ended = _rollout(1)
    assert ended > 0  # the comparison covers terminations and autoresets
    for threads in sorted({2, jit.max_threads()} - {1}):
        if threads > jit.max_threads():
            continue
        many, _ = _rollout(threads)
        for a, b in zip(one, many):
            np.testing.assert_array_equal(a, b)


def test_num_threads_defaults_to_all_cores_and_is_checked():
    assert QuadAttitudeVectorEnv(2).task.num_threads == jit.max_threads()
    for bad in (0, -1, 1.5, jit.max_threads() + 1, True):
        with pytest.raises(ValueError, match="num_threads"):
            QuadAttitudeVectorEnv(2, num_threads=bad)


@pytest.mark.skipif("NUMBA_THREADING_LAYER" in os.environ, reason="the user chose the layer")
@pytest.mark.skipif(jit.max_threads() < 2, reason="one core: no parallel kernel runs")
def test_parallel_kernels_run_on_tbb_when_installed_and_never_on_openmp():
    import numba

    env = QuadAttitudeVectorEnv(THREAD_ROWS, num_threads=jit.max_threads())
    env.reset(seed=0)
    env.step(np.zeros((THREAD_ROWS, 3)))
    layer = numba.threading_layer()
    assert layer in jit.THREADING_LAYERS
    if _tbb_installed():
        assert layer == "tbb"


def _tbb_installed() -> bool:
    from importlib import metadata

    try:
        return metadata.files("tbb") is not None
    except metadata.PackageNotFoundError:
        return False
