"""A runaway rotation ends as a defined termination ("spin"), every value stays finite, the reward is the sum
of its terms on every step, and the two kernel backends agree on it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env import jit
from quad_attitude_env.kernel import REWARD_TERMS
from quad_attitude_env.task import RATE_BOUND, SPIN_LIMIT
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv


def _term_sum(info):
    total = 0.0
    for term in REWARD_TERMS:  # the kernel's order of addition
        total = total + info[f"reward/{term}"]
    return total


def _finite_values(info) -> bool:
    return all(np.all(np.isfinite(v)) for v in info.values() if isinstance(v, np.ndarray) and v.dtype.kind == "f")


def zero_actions_on_hard(backend: str, n: int = 256, steps: int = 1000):
    """The reproduction: ``n`` envs of ``hard`` (a failed rotor's yaw torque, nothing to damp it), zero actions."""
    env = QuadAttitudeVectorEnv(n, "hard", backend=backend)
    env.reset(seed=1004)
    rewards, ends = [], []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(np.zeros((n, 3)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward)) and _finite_values(info)
        np.testing.assert_array_equal(reward, _term_sum(info))
        if terminated.any():
            ended = np.flatnonzero(terminated)
            ends += list(info["termination"][ended])
            rates = np.linalg.norm(info["rates"][ended], axis=1)
            spun = info["termination"][ended] == "spin"
            assert np.all(rates[spun] > SPIN_LIMIT) and np.all(rates[spun] < 1.1 * SPIN_LIMIT)
        rewards.append(reward)
    return np.array(rewards), ends


def test_a_yaw_runaway_ends_as_spin_with_every_value_finite():
    _, ends = zero_actions_on_hard("numba")
    assert "nonfinite" not in ends
    assert ends.count("spin") >= 5 and set(ends) == {"tilt", "spin"}


def sustained_yaw_torque(backend: str):
    """One ``seed`` episode under a sustained 30 % yaw torque: the observations, rewards and step infos until
    it ends."""
    env = gym.make("QuadAttitude-v0", scenario="seed", disturbances={"sinusoid_noise": False})
    env.unwrapped.task.backend = backend
    env.reset(seed=0, options={"initial_angles": [0.0, 0.0, 0.0], "initial_rates": [0.0, 0.0, 0.0]})
    steps = []
    for _ in range(5000):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.3]))
        steps.append((obs, reward, terminated, info))
        if terminated or truncated:
            break
    return env, steps


@pytest.mark.parametrize("backend", jit.BACKENDS)
def test_a_sustained_yaw_torque_terminates_at_the_limit_before_anything_diverges(backend):
    env, steps = sustained_yaw_torque(backend)
    for obs, reward, _, info in steps:
        assert np.all(np.isfinite(obs)) and _finite_values(info) and reward == _term_sum(info)
    obs, _, terminated, info = steps[-1]
    assert terminated and info["termination"] == "spin" and info["spinning"] and not info["tilted"]
    assert np.linalg.norm(steps[-2][3]["rates"]) <= SPIN_LIMIT < np.linalg.norm(info["rates"])  # the first step past
    assert info["reward/crash"] == -env.unwrapped.scenario.reward.crash_penalty
    assert obs[env.unwrapped.obs_slices["rates"]][2] == RATE_BOUND  # the gyro reading saturated before


def test_the_backends_agree_on_the_runaway():
    _, numpy_steps = sustained_yaw_torque("numpy")
    _, numba_steps = sustained_yaw_torque("numba")
    assert len(numpy_steps) == len(numba_steps) > 10
    for (o1, r1, t1, i1), (o2, r2, t2, i2) in zip(numpy_steps, numba_steps):
        assert t1 == t2 and i1.get("termination") == i2.get("termination")
        np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose([r1, *i1["rates"]], [r2, *i2["rates"]], rtol=1e-10, atol=1e-10)
