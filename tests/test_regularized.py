"""The CAPS gain penalty (agents.regularized): its estimate is the actor's Jacobian norm, its gradient lowers
that norm, it survives a save/load round trip, and bad settings name the field."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from agents.regularized import GainPenaltyPolicy


def _policy(**kwargs) -> GainPenaltyPolicy:
    space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    act = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    th.manual_seed(0)
    return GainPenaltyPolicy(space, act, lambda _: 1e-3, net_arch=[16, 16], activation_fn=th.nn.Tanh, **kwargs)


def test_the_estimate_is_the_squared_frobenius_norm_of_the_mean_actions_jacobian():
    policy = _policy(gain_sigma=1e-3, gain_samples=20000)
    obs = th.full((20000, 6), 0.3)
    jac = th.autograd.functional.jacobian(lambda s: policy.mean_action(s[None])[0], obs[0])
    with th.no_grad():
        estimate = float(policy.gain_estimate(obs))
    assert estimate == pytest.approx(float((jac**2).sum()), rel=0.05)


def test_its_gradient_lowers_the_gain_and_leaves_the_critic_alone():
    policy = _policy(gain_penalty=10.0, gain_sigma=0.05)
    obs = th.randn(512, 6)
    with th.no_grad():
        before = float(policy.gain_estimate(obs))
        critic = [p.clone() for p in policy.mlp_extractor.value_net.parameters()]
    policy.set_training_mode(True)
    for _ in range(50):
        policy.optimizer.zero_grad()
        policy.evaluate_actions(obs, th.zeros(512, 3))  # records the minibatch, as PPO's train does
        policy.optimizer.step()  # the pre-step hook adds the penalty's gradient
    with th.no_grad():
        after = float(policy.gain_estimate(obs))
    assert after < 0.5 * before
    assert policy.last_gain_penalty > 0
    for old, new in zip(critic, policy.mlp_extractor.value_net.parameters(), strict=True):
        assert th.equal(old, new)  # exact: nothing but the actor's loss term ran


def test_no_penalty_changes_nothing():
    policy = _policy(gain_penalty=0.0)
    weights = [p.clone() for p in policy.parameters()]
    policy.set_training_mode(True)
    policy.optimizer.zero_grad()
    policy.evaluate_actions(th.randn(8, 6), th.zeros(8, 3))
    policy.optimizer.step()  # no loss backpropagated, no penalty: no gradient
    for old, new in zip(weights, policy.parameters(), strict=True):
        assert th.equal(old, new)  # exact: no update


@pytest.mark.parametrize(("field", "value"), [("gain_penalty", -1.0), ("gain_sigma", 0.0), ("gain_samples", 0)])
def test_a_bad_setting_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        _policy(**{field: value})


def test_a_saved_model_keeps_its_penalty(tmp_path):
    from stable_baselines3 import PPO

    env = gym.make("Pendulum-v1")
    model = PPO(GainPenaltyPolicy, env, n_steps=64, batch_size=32, n_epochs=1, device="cpu", seed=0,
                policy_kwargs={"gain_penalty": 0.5, "gain_sigma": 0.1, "net_arch": [8]})  # fmt: skip
    model.learn(64)
    assert model.policy.last_gain_penalty > 0  # the hook ran inside PPO's own update
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    assert (loaded.policy.gain_penalty, loaded.policy.gain_sigma) == (0.5, 0.1)
