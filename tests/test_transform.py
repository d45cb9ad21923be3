"""The batched training-wrapper form (agents.transform): one Transform, run by the gym and the VecEnv adapter."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium import spaces

import quad_attitude_env  # noqa: F401
from agents.config import import_by_name
from agents.transform import Transform, TransformEnv, TransformVecEnv
from quad_attitude_env import make_scenario
from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv
from quad_attitude_env.task import OBS_DIM

HYPERPARAMS = Path(__file__).resolve().parents[1] / "agents" / "hyperparams"


class StepCount(Transform):
    """Toy transform: appends the episode's step count, multiplies the action by ``sign``, adds ``bonus`` to the
    reward; its info echoes the action it received."""

    def __init__(self, scenario, sign: float = 1.0, bonus: float = 0.0):
        super().__init__(scenario)
        self.sign, self.bonus = sign, bonus

    def observation_space(self, space):
        low, high = np.append(space.low, np.float32(0)), np.append(space.high, np.float32(np.inf))
        return spaces.Box(low, high, dtype=np.float32)

    def action(self, action, memory):
        return (self.sign * np.asarray(action)).astype(np.float32)

    def start(self, obs, env, rows):
        k = np.zeros(len(obs))
        return np.concatenate([obs, k[:, None]], axis=1).astype(np.float32), {"k": k}, {}

    def step(self, obs, reward, memory, action, env):
        k = memory["k"] + 1
        out = np.concatenate([obs, k[:, None]], axis=1).astype(np.float32)
        return out, reward + self.bonus, {"k": k}, {"received": np.asarray(action)}


def test_gym_adapter_runs_the_pipeline_innermost_first():
    """Two sign flips cancel (the agent's action reaches the env unchanged); each stage appends its count; the
    outer stage receives the agent's action; rewards get both bonuses; reset starts the counts over."""
    kw = {"episode_seconds": 0.2}
    raw = gym.make("QuadAttitude-v0", **kw)
    scenario = raw.unwrapped.scenario
    env = TransformEnv(
        gym.make("QuadAttitude-v0", **kw), [StepCount(scenario, -1.0, 1.0), StepCount(scenario, -1.0, 2.0)]
    )
    assert env.observation_space.shape == (OBS_DIM + 2,)
    obs, _ = env.reset(seed=4)
    ref, _ = raw.reset(seed=4)
    np.testing.assert_array_equal(obs, np.append(ref, [0.0, 0.0]).astype(np.float32))
    rng = np.random.default_rng(0)
    for t in range(1, 6):
        a = rng.uniform(-0.1, 0.1, 3).astype(np.float32)
        obs, r, *_, info = env.step(a)
        ref, r_ref, *_ = raw.step(a)
        np.testing.assert_array_equal(obs, np.append(ref, [t, t]).astype(np.float32))
        assert r == pytest.approx(r_ref + 3.0, abs=1e-12)
        np.testing.assert_array_equal(info["received"], a)  # the outer stage's input (its info is written last)
        assert env.memory(env.transforms[1])["k"][0] == t
    obs, _ = env.reset(seed=5)
    assert obs[-2:].tolist() == [0.0, 0.0]


def test_vec_adapter_steps_ended_rows_on_their_terminal_observation_then_starts_them():
    n = 3
    venv = QuadAttitudeSB3VecEnv(n, episode_seconds=0.05)
    pipeline = TransformVecEnv(venv, [StepCount(venv.venv.scenario)])
    (count,) = pipeline.transforms
    assert pipeline.find(StepCount) is count and pipeline.find(type(None)) is None
    pipeline.seed(0)
    obs = pipeline.reset()
    assert obs.shape == (n, OBS_DIM + 1) and np.all(obs[:, -1] == 0)
    steps, ended = 0, 0
    for _ in range(12):
        obs, _, dones, infos = pipeline.step(np.zeros((n, 3), np.float32))
        steps += 1
        for i in range(n):
            if dones[i]:
                ended += 1
                assert infos[i]["terminal_observation"][-1] == steps and obs[i, -1] == 0
            else:
                assert obs[i, -1] == steps
        if dones.any():
            assert np.all(dones)  # equal-length episodes under zero action (no crash in 5 steps)
            steps = 0
        np.testing.assert_array_equal(pipeline.memory(count)["k"], obs[:, -1])
    assert ended >= n


def test_a_transform_class_called_with_a_gym_env_gives_its_gym_form():
    """rl-zoo3 applies a file's ``env_wrapper`` as ``cls(env, **kwargs)``: that is ``cls.wrap(env, **kwargs)``."""
    from agents.wrappers import HistoryFeatures, ScaledAction

    env = ScaledAction(HistoryFeatures(gym.make("QuadAttitude-v0"), integral_tau=0.5), 0.5)
    assert isinstance(env, TransformEnv) and isinstance(env.env, TransformEnv)
    assert env.transforms[0].scale.tolist() == [0.5] * 3 and env.env.transforms[0].integral_tau == 0.5
    ref = HistoryFeatures.wrap(gym.make("QuadAttitude-v0"), integral_tau=0.5)
    np.testing.assert_array_equal(env.reset(seed=2)[0], ref.reset(seed=2)[0])
    with pytest.raises(TypeError, match=r"HistoryFeatures\.wrap_vec"):
        HistoryFeatures(QuadAttitudeSB3VecEnv(2))


def _wrapper_names() -> set[str]:
    names = set()
    for path in sorted(HYPERPARAMS.rglob("*.yml")):
        for entry in yaml.safe_load(path.read_text()).values():
            for item in entry.get("env_wrapper") or []:
                names.update(item if isinstance(item, dict) else [item])
    return names


def test_every_wrapper_of_the_hyperparameter_files_is_one_batched_transform():
    """The ``env_wrapper`` names of every shipped hyperparameter file are Transform classes (one form, no
    ``vec_wrapper`` twin), and each builds on a scenario with its defaults."""
    names = _wrapper_names()
    assert {"agents.wrappers.HistoryFeatures", "agents.residual.ResidualWrapper"} <= names
    scenario = make_scenario("default")
    for name in sorted(names):
        cls = import_by_name(name)
        assert isinstance(cls, type) and issubclass(cls, Transform), name
        assert not hasattr(cls, "vec_wrapper"), name
        cls(scenario)
