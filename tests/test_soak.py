"""Random actions over every scenario: no NaN, no exception, observations inside the space."""

import gymnasium as gym
import numpy as np
import pytest

from quad_attitude_env import ENV_ID, SCENARIOS

STEPS_PER_SCENARIO = 35_000  # 3 scenarios → 105 000 steps in the default run


def soak(scenario: str, steps: int) -> int:
    env = gym.make(ENV_ID, scenario=scenario)
    rng = np.random.default_rng(42)
    obs, _ = env.reset(seed=0)
    episodes = 0
    for _ in range(steps):
        # mostly full-range noise, sometimes held extreme commands that tumble the vehicle
        action = rng.uniform(-1, 1, 3) if rng.uniform() < 0.7 else np.sign(rng.uniform(-1, 1, 3))
        obs, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        assert np.isfinite(reward)
        assert env.observation_space.contains(obs)
        assert np.all(np.isfinite(info["rotor_rpm"]))
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
    return episodes


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_random_action_soak(scenario):
    assert soak(scenario, STEPS_PER_SCENARIO) > 0
