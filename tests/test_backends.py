"""The vector backend equals the serial one for the shipped policies; learned agents predict independently of
the batch size (the float64 mean action of :mod:`agents.inference`); metrics-only records."""

import numpy as np
import pytest
from rows import same_rows

from quad_attitude_env.env import QuadAttitudeEnv
from quad_attitude_env.evaluation import evaluate, rollout, rollout_batch
from quad_attitude_env.evaluation.reports import episodes_csv
from quad_attitude_env.rollout import METRICS, _Recorder

pytest.importorskip("stable_baselines3")
SHIPPED = ("pid", "ppn_pi_tuned", "ppo", "residual", "residual_pid")


def _observations(n: int, seed: int = 0) -> np.ndarray:
    """``n`` env observations from the middle of PID-flown episodes on ``hard`` (realistic inputs)."""
    import controllers

    env = QuadAttitudeEnv("hard")
    pid = controllers.CascadePID.from_env(env)
    out = []
    for k in range(n):
        obs, _ = env.reset(seed=seed + k)
        state = None
        for _ in range(1 + k % 7):
            action, state = pid.predict(obs[None], state, np.array([state is None]))
            obs, *_ = env.step(action[0])
        out.append(obs)
    return np.asarray(out, dtype=np.float32)


def _max_row_difference(a: list[dict], b: list[dict]) -> float:
    """Largest |difference| over every numeric column of two lists of rows (non-numeric ones must be equal)."""
    worst = 0.0
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for key, va in ra.items():
            vb = rb[key]
            if isinstance(va, float):
                assert np.isnan(va) == np.isnan(vb), key
                worst = max(worst, 0.0 if np.isnan(va) else abs(va - vb))
            else:
                assert va == vb, (key, va, vb)
    return worst


@pytest.mark.parametrize("name", ["ppo", "residual", "residual_pid"])
def test_learned_agent_predicts_each_row_as_alone(name):
    """A batch of 37 rows gives each row bit for bit what a batch of one gives it, memory included."""
    from quad_attitude_env.evaluation.registry import make_policy

    policy = make_policy(name)
    obs = _observations(37)
    start = np.ones(37, dtype=bool)
    batch, state = policy.predict(obs, None, start, deterministic=True)
    again, _ = policy.predict(obs, state, ~start, deterministic=True)  # a second step: the memory is used
    for i in range(37):
        one, s1 = policy.predict(obs[i : i + 1], None, start[:1], deterministic=True)
        np.testing.assert_array_equal(one[0], batch[i])
        two, _ = policy.predict(obs[i : i + 1], s1, ~start[:1], deterministic=True)
        np.testing.assert_array_equal(two[0], again[i])


def test_mean_action_matches_sb3_predict_within_float32():
    from agents import load_agent
    from agents.inference import MlpMeanAction

    agent = load_agent("ppo", source="zip")  # the SB3 model, to compare with
    assert isinstance(agent.mean_action, MlpMeanAction)
    x = agent.normalize(agent_obs(agent, _observations(37)))
    ours = agent.mean_action(x)
    theirs, _ = agent.model.predict(x, deterministic=True)
    assert np.abs(ours - theirs).max() < 2e-6
    assert np.array_equal(ours, np.concatenate([agent.mean_action(x[i : i + 1]) for i in range(len(x))]))


def agent_obs(agent, obs: np.ndarray) -> np.ndarray:
    """The agent's network input before normalization (the env observation plus its history features, and zeros
    for the privileged dims an asymmetric critic saw in training)."""
    from agents.wrappers import history_features

    feats, _ = history_features(
        obs, None, None, agent.history_alpha, agent.integral_lambda, agent.fine_scale, agent.delta_rates,
        agent.action_history,
    )
    return np.concatenate([feats, np.zeros((len(feats), agent.privileged_dims), feats.dtype)], axis=1)


@pytest.mark.parametrize("activation", ["ReLU", "Tanh"])
def test_mean_action_of_a_fresh_ppo(activation):
    """Any SB3 ``MlpPolicy`` with a covered activation: the float64 path agrees with SB3's own ``predict``."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from torch import nn

    from agents.inference import MlpMeanAction

    env = gym.make("Pendulum-v1")
    kwargs = {"net_arch": [32, 16], "activation_fn": getattr(nn, activation), "log_std_init": -1.0}
    model = PPO("MlpPolicy", env, policy_kwargs=kwargs, seed=0, device="cpu")
    with torch.no_grad():  # a larger output than at initialization, so the clipping to [-2, 2] is exercised
        model.policy.action_net.weight.normal_(0.0, 3.0)
    mean = MlpMeanAction.from_model(model)
    assert mean is not None and mean.act_dim == 1
    x = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
    theirs, _ = model.predict(x, deterministic=True)
    ours = mean(x)
    assert np.abs(ours - theirs).max() < 1e-5
    assert ours.max() == 2.0 and ours.min() == -2.0  # clipped to the action space, as SB3 does


def test_uncovered_models_fall_back_to_their_own_predict():
    import gymnasium as gym
    from stable_baselines3 import PPO
    from torch import nn

    from agents.inference import MlpMeanAction
    from agents.policy import LearnedAgent

    env = gym.make("Pendulum-v1")
    elu = PPO("MlpPolicy", env, policy_kwargs={"activation_fn": nn.ELU}, seed=0, device="cpu")
    assert MlpMeanAction.from_model(elu) is None
    assert MlpMeanAction.from_model(object()) is None
    agent = LearnedAgent(elu)
    assert agent.mean_action is None
    x = np.zeros((2, 3), dtype=np.float32)
    np.testing.assert_array_equal(agent.predict(x, deterministic=True)[0], elu.predict(x, deterministic=True)[0])
    with pytest.raises(ValueError, match="activation"):
        MlpMeanAction([(np.ones((2, 3)), np.zeros(2), "ELU")], -1.0, 1.0)
    with pytest.raises(ValueError, match="layers\\[1\\]"):
        MlpMeanAction([(np.ones((2, 3)), np.zeros(2), "Tanh"), (np.ones((1, 3)), np.zeros(1), "Identity")], -1, 1)


@pytest.mark.parametrize("scenario", ["default", "hard"])
def test_vector_equals_serial_for_the_shipped_policies(scenario):
    """The issue's equality test: every metric to <= 1e-9 (in fact exactly) and the same ``episodes.csv``."""
    seeds = range(3)
    runs = {b: evaluate(list(SHIPPED), scenario, seeds=seeds, backend=b) for b in ("serial", "vector")}
    assert _max_row_difference(runs["serial"].rows, runs["vector"].rows) <= 1e-9
    assert episodes_csv(runs["serial"]) == episodes_csv(runs["vector"])
    metrics_only = evaluate(list(SHIPPED), scenario, seeds=seeds, keep_trajectories=False, batch_size=2)
    assert same_rows(metrics_only.rows, runs["vector"].rows)
    for name in SHIPPED:
        for a, b in zip(runs["serial"].trajectories[name], runs["vector"].trajectories[name]):
            np.testing.assert_array_equal(a.action, b.action)
            np.testing.assert_array_equal(a.euler, b.euler)


def test_vector_is_the_default_backend_and_batches_do_not_matter():
    import inspect

    assert inspect.signature(evaluate).parameters["backend"].default == "vector"
    with pytest.raises(ValueError, match="batch_size"):
        evaluate(["pid"], "seed", seeds=[0], batch_size=0)
    one = evaluate(["pid", "ppo"], "hard", seeds=range(5), keep_trajectories=False, episode_seconds=1.0)
    split = evaluate(["pid", "ppo"], "hard", seeds=range(5), batch_size=2, jobs=2, episode_seconds=1.0)
    assert same_rows(one.rows, split.rows) and [t.seed for t in split.trajectories["ppo"]] == list(range(5))


class _NoRates:
    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.clip(0.3 * np.asarray(obs)[:, 12:15], -1, 1).astype(np.float32), state


def test_metrics_only_records_what_the_metrics_read():
    import controllers
    from quad_attitude_env.metrics import episode_metrics

    env = QuadAttitudeEnv("default", episode_seconds=0.5)
    pid = controllers.CascadePID.from_env(env)
    for policy, needs_reference in ((pid, False), (_NoRates(), True)):
        full = rollout(policy, env, 4)
        slim = rollout(policy, env, 4, record=METRICS)
        batch = rollout_batch(policy, seeds=[4, 3], record=METRICS, episode_seconds=0.5)[0]
        assert episode_metrics(full) == episode_metrics(slim) == episode_metrics(batch)
        assert slim.torque is None and slim.action is None and slim.rotor_rpm is None
        assert (slim.euler is not None) == needs_reference
        np.testing.assert_array_equal(full.angle_error, slim.angle_error)
    with pytest.raises(ValueError, match="record"):
        rollout(pid, env, 0, record=["euler", "nope"])


def test_recorder_grows_and_rows_are_views():
    rec = _Recorder(2, capacity=2, batched=True)
    for k in range(5):
        rec.write({"x": np.array([[k, 10 + k], [-k, -10 - k]], dtype=float), "t": np.array([k, k]), "gone": None})
    assert rec.capacity == 8 and rec.steps == 5 and set(rec.arrays) == {"x", "t"}
    row = rec.row(1, 4)
    np.testing.assert_array_equal(row["x"], [[-k, -10 - k] for k in range(4)])
    np.testing.assert_array_equal(row["t"], np.arange(4))
    assert np.shares_memory(row["x"], rec.arrays["x"])
