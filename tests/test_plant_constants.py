"""One source of truth for dt, rotor lag and the plant constants: the wrappers and the agents read them from the
env or its scenario. Each test here failed before that was so (the features assumed 100 Hz and a 30 ms rotor lag,
and a loaded residual's base ran at the default rate)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

ULPS = 4 * np.finfo(np.float64).eps
"""Relative tolerance of a few ulp: numpy's exp (a SIMD kernel chosen by CPU) and the package's math.exp may
differ in the last bit (they do on AVX-512)."""


def _lag(dt: float, tau: float) -> float:
    return float(1.0 - np.exp(-dt / tau))


def test_history_features_use_the_scenarios_rotor_lag_and_rate():
    from agents.wrappers import HistoryFeatures

    ideal = HistoryFeatures(gym.make("QuadAttitude-v0", scenario="seed_ideal").unwrapped.scenario)
    scenario = ideal.scenario
    assert (scenario.dt, scenario.params.motor_tau) == (1 / 500, 0.003)
    assert ideal.alpha == pytest.approx(_lag(1 / 500, 0.003), rel=ULPS, abs=0)
    fast = HistoryFeatures(gym.make("QuadAttitude-v0", control_hz=200).unwrapped.scenario, integral_tau=0.5)
    assert fast.alpha == pytest.approx(_lag(1 / 200, 0.03), rel=ULPS, abs=0)
    assert fast.lam == pytest.approx(np.exp(-(1 / 200) / 0.5), rel=ULPS, abs=0)


@pytest.mark.parametrize("env_kwargs", [{"control_hz": 200.0}, {"scenario": "seed_ideal"}])
def test_native_history_features_equal_the_gym_wrapper_at_any_rate(env_kwargs):
    """``--vec native`` builds the same features as the per-env wrapper, at 200 Hz and on seed_ideal (3 ms lag)."""
    from agents.config import Hyperparams, TrainConfig
    from agents.training import make_vec_env

    hp = Hyperparams(env_wrapper=[("agents.wrappers.HistoryFeatures", {"integral_tau": 0.5})])
    envs = {}
    for vec in ("dummy", "native"):
        cfg = TrainConfig(vec=vec, scenario=env_kwargs.get("scenario", "default"))
        cfg.env_overrides = {"episode_seconds": 0.2, **{k: v for k, v in env_kwargs.items() if k != "scenario"}}
        envs[vec] = make_vec_env(hp, cfg, 2, None)
        envs[vec].seed(3)
    obs = {k: v.reset() for k, v in envs.items()}
    np.testing.assert_allclose(obs["dummy"], obs["native"], atol=1e-6)
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.uniform(-0.3, 0.3, size=(2, 3)).astype(np.float32)
        out = {k: v.step(a)[0] for k, v in envs.items()}
        np.testing.assert_allclose(out["dummy"], out["native"], atol=1e-5)
    for v in envs.values():
        v.close()


def test_loaded_residual_base_runs_at_the_training_rate():
    from agents.residual import ResidualPolicy, residual_kwargs_from_meta

    meta = {
        "env_wrapper": [["agents.residual.ResidualWrapper", {"base": "pid", "base_params": "hand", "beta": 0.1}]],
        "env_kwargs": {"scenario": "default", "control_hz": 200.0, "reward": {"angle_scale": 0.5}},
    }
    policy = ResidualPolicy.from_config(None, **residual_kwargs_from_meta(meta))
    assert policy.base.dt == 1 / 200


def test_loaded_agent_history_features_use_the_training_scenario(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from agents import load_agent
    from agents.wrappers import HistoryFeatures

    env = HistoryFeatures.wrap(gym.make("QuadAttitude-v0", scenario="seed_ideal", episode_seconds=0.1))
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, policy_kwargs={"net_arch": [8]}, device="cpu").save(
        tmp_path / "model.zip"
    )
    meta = {
        "kind": "ppo",
        "env_kwargs": {"scenario": "seed_ideal", "episode_seconds": 0.1},
        "env_wrapper": [["agents.wrappers.HistoryFeatures", {}]],
    }
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    agent = load_agent(tmp_path)
    assert agent.history_alpha == env.transforms[0].alpha  # the same package function on both sides
    assert agent.history_alpha == pytest.approx(_lag(1 / 500, 0.003), rel=ULPS, abs=0)
