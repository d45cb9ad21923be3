"""Residual RL: zero residual ≡ base, applied actions in bounds, base state reset, save/load, vector envs."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401
from agents import LearnedAgent, load_agent
from agents.config import TrainConfig
from agents.residual import ResidualPolicy, ResidualWrapper, ZeroInitMlpPolicy, make_base
from agents.training import EnvFactory, train

# Bases that need no tuned-gains file (the shipped configuration uses the tuned PPN-PI).
BASES = [("pid", "hand"), ("ppn_pi", "paper")]
EP = {"episode_seconds": 1.0}


def _untrained(env: gym.Env):
    from stable_baselines3 import PPO

    return PPO(
        ZeroInitMlpPolicy, env, n_steps=64, batch_size=64, seed=0, device="cpu", policy_kwargs={"log_std_init": -3.0}
    )


def _episode(policy, env, seed):
    obs, _ = env.reset(seed=seed)
    state, start, actions, ret, done = None, np.array([True]), [], 0.0, False
    while not done:
        a, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.array([False])
        actions.append(np.asarray(a, dtype=np.float64))
        obs, r, term, trunc, _ = env.step(a)
        ret += r
        done = term or trunc
    return np.array(actions), ret


@pytest.mark.parametrize("base,params", BASES)
def test_zero_residual_is_base(base, params):
    raw = gym.make("QuadAttitude-v0", **EP)
    wrapped = ResidualWrapper.wrap(gym.make("QuadAttitude-v0", **EP), base=base, base_params=params, beta=0.3)
    model = _untrained(wrapped)
    combined = ResidualPolicy(make_base(raw, base, params), LearnedAgent(model), beta=0.3)
    for seed in (0, 1):
        a_base, r_base = _episode(make_base(raw, base, params), raw, seed)
        a_res, r_res = _episode(combined, raw, seed)
        np.testing.assert_array_equal(a_res, a_base.astype(np.float32))
        assert r_res == r_base
        # Inside the wrapper: the untrained agent's deterministic action is exactly zero → same return.
        obs, _ = wrapped.reset(seed=seed)
        ret, done, k = 0.0, False, 0
        while not done:
            res, _ = model.predict(obs, deterministic=True)
            np.testing.assert_array_equal(res, 0.0)
            obs, r, term, trunc, info = wrapped.step(res)
            np.testing.assert_allclose(info["applied_action"], a_base[k], rtol=0, atol=1e-7)
            ret, done, k = ret + r, term or trunc, k + 1
        assert ret == pytest.approx(r_base, abs=1e-9)


def test_applied_action_in_bounds_and_observation():
    env = ResidualWrapper.wrap(gym.make("QuadAttitude-v0", **EP), base="pid", base_params="hand", beta=0.5)
    assert env.observation_space.shape == (22,)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        assert env.observation_space.contains(obs)
        obs, _, term, trunc, info = env.step(rng.uniform(-3, 3, size=3))
        assert np.all(np.abs(info["applied_action"]) <= 1.0)
        np.testing.assert_allclose(
            info["applied_action"], np.clip(info["base_action"] + 0.5 * np.clip(info["residual"], -1, 1), -1, 1)
        )
        if term or trunc:
            obs, _ = env.reset()
    plain = ResidualWrapper.wrap(
        gym.make("QuadAttitude-v0", **EP), base="pid", base_params="hand", include_base_action=False
    )
    assert plain.observation_space.shape == (19,)


def test_base_state_resets_with_env():
    env = ResidualWrapper.wrap(gym.make("QuadAttitude-v0", **EP), base="pid", base_params="hand", beta=0.2)
    (residual,) = env.transforms

    def state():
        return np.array(env.memory(residual)["state"], copy=True)

    obs0, info0 = env.reset(seed=5)
    state0 = state()
    for _ in range(30):
        env.step(np.ones(3))
    assert not np.array_equal(state(), state0)
    obs1, info1 = env.reset(seed=5)
    np.testing.assert_array_equal(obs1, obs0)
    np.testing.assert_array_equal(state(), state0)
    np.testing.assert_array_equal(info1["base_action"], info0["base_action"])


def test_subproc_and_dummy_vec_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    wrapper = [("agents.residual.ResidualWrapper", {"base": "pid", "base_params": "hand", "beta": 0.1})]
    fns = [EnvFactory(EP, wrapper) for _ in range(2)]
    for cls in (DummyVecEnv, SubprocVecEnv):
        venv = cls(fns) if cls is DummyVecEnv else cls(fns, start_method="fork")
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, 22)
        for _ in range(5):
            obs, *_ = venv.step(np.zeros((2, 3), dtype=np.float32))
        venv.close()


def test_train_save_load_round_trip(tmp_path: Path):
    hp = tmp_path / "res.yml"
    hp.write_text(
        "QuadAttitude-v0:\n"
        "  env_wrapper:\n"
        "    - agents.residual.ResidualWrapper: {base: pid, base_params: hand, beta: 0.1}\n"
        "  n_envs: 2\n  n_timesteps: 512\n  policy: 'agents.residual.ZeroInitMlpPolicy'\n"
        "  normalize: true\n  n_steps: 256\n  batch_size: 128\n  n_epochs: 2\n"
        '  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[32, 32])"\n'
    )
    out = tmp_path / "run"
    train(
        TrainConfig(hyperparams=str(hp), out=str(out), env_overrides=EP, eval_freq=0, progress=False, checkpoint_freq=0)
    )
    meta = json.loads((out / "meta.json").read_text())
    assert meta["kind"] == "residual" and meta["num_timesteps"] == 512
    assert meta["residual"]["base"] == "pid" and meta["residual"]["beta"] == 0.1
    assert meta["residual"]["base_params"]["att_p"]
    policy = load_agent(out)
    assert isinstance(policy, ResidualPolicy) and policy.beta == 0.1
    again = load_agent(out / "model.zip")
    env = gym.make("QuadAttitude-v0", **EP)
    a1, _ = _episode(policy, env, 3)
    a2, _ = _episode(again, env, 3)
    np.testing.assert_array_equal(a1, a2)
    assert np.all(np.abs(a1) <= 1)


@pytest.mark.parametrize("name", ["residual", "residual_pid"])
def test_shipped_residual_loads_and_flies(name):
    from agents import BUILTIN, PRETRAINED_DIR

    if not (PRETRAINED_DIR / f"{BUILTIN[name]}.zip").exists():
        pytest.skip(f"no shipped {name} model")
    policy = load_agent(name)
    assert isinstance(policy, ResidualPolicy)
    meta = json.loads((PRETRAINED_DIR / f"{BUILTIN[name]}.json").read_text())
    assert meta["kind"] == "residual" and meta["residual"]["base_params"] and "eval" in meta
    env = gym.make("QuadAttitude-v0", scenario="default", episode_seconds=2)
    actions, _ = _episode(policy, env, 0)
    assert len(actions) == 200 and np.all(np.abs(actions) <= 1)
