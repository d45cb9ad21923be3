"""Gymnasium conventions: the spec reports the real episode length; TimeAwareObservation and max_episode_steps."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeAwareObservation

import quad_attitude_env  # noqa: F401  (registers the id)
from quad_attitude_env import ENV_ID


def _length(env: gym.Env) -> int:
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        _, _, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
        if terminated or truncated:
            return steps


@pytest.mark.parametrize(
    ("kwargs", "steps"),
    [
        ({}, 1000),
        ({"scenario": "seed"}, 1000),
        ({"control_hz": 200, "episode_seconds": 0.5}, 100),
        ({"control_hz": 50, "episode_seconds": 0.3}, 15),
        ({"scenario": "hard", "episode_seconds": 0.25}, 25),
    ],
)
def test_spec_reports_the_episode_length(kwargs, steps):
    env = gym.make(ENV_ID, **kwargs)
    assert env.spec.max_episode_steps == steps == env.unwrapped.scenario.n_steps
    if steps <= 100:
        assert _length(env) == steps


def test_time_aware_observation_works():
    env = TimeAwareObservation(gym.make(ENV_ID, control_hz=100, episode_seconds=0.2))
    assert env.observation_space.shape == (quad_attitude_env.OBS_DIM + 1,)
    obs, _ = env.reset(seed=1)
    assert obs[-1] == 0.0
    for k in range(1, 21):
        obs, _, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
        assert obs[-1] == pytest.approx(k)
    assert truncated and not terminated


def test_max_episode_steps_adds_a_shorter_limit():
    env = gym.make(ENV_ID, max_episode_steps=7)
    assert env.spec.max_episode_steps == 7
    assert _length(env) == 7
    longer = gym.make(ENV_ID, episode_seconds=0.05, max_episode_steps=50)  # the env's own 5 steps come first
    assert _length(longer) == 5


def test_remade_from_its_spec():
    env = gym.make(ENV_ID, episode_seconds=0.1)
    again = gym.make(env.spec)
    assert again.spec.max_episode_steps == 10 and _length(again) == 10


def test_sb3_evaluate_policy_without_the_monitor_warning():
    """Wrapping the env in SB3's Monitor is what silences evaluate_policy's warning. The warning guards against
    reward-modifying wrappers; no wrapper of this package changes the reward, so the bare env's returns are right."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    from quad_attitude_env.evaluation import make_policy

    policy = make_policy("pid")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        wrapped = evaluate_policy(policy, Monitor(gym.make(ENV_ID, episode_seconds=0.2)), n_eval_episodes=2)
    with pytest.warns(UserWarning, match="Monitor"):
        bare = evaluate_policy(policy, gym.make(ENV_ID, episode_seconds=0.2), n_eval_episodes=2)
    assert np.isfinite([*wrapped, *bare]).all()
