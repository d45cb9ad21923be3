"""Robust-training pieces: past-action features, the asymmetric actor–critic, RecurrentPPO behind ``predict``,
the ``train`` scenario and the wall-clock budget."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from script_runs import train_meta

import quad_attitude_env  # noqa: F401
from quad_attitude_env import make_scenario
from quad_attitude_env.task import OBS_DIM, OBS_SLICES

ROOT = Path(__file__).resolve().parents[1]


def test_action_history_holds_the_actions_before_prev_action():
    """HistoryFeatures(action_history=3) appends a_{t-2}, a_{t-3}, a_{t-4} (the env's applied actions, exactly);
    before the episode has them, the first observation's prev_action (zero) stands in."""
    from agents.wrappers import HistoryFeatures

    env = HistoryFeatures.wrap(gym.make("QuadAttitude-v0", episode_seconds=1), action_history=3)
    assert env.observation_space.shape == (OBS_DIM + 6 + 9,)
    obs, _ = env.reset(seed=1)
    actions = [np.full(3, 0.01 * (k + 1), np.float32) for k in range(8)]
    np.testing.assert_array_equal(obs[-9:], np.zeros(9, np.float32))
    for t, a in enumerate(actions):
        obs, *_ = env.step(a)
        np.testing.assert_array_equal(obs[OBS_SLICES["prev_action"]], a)  # a_{t-1} from the env itself
        expected = [actions[t - j] if t - j >= 0 else np.zeros(3, np.float32) for j in (1, 2, 3)]
        np.testing.assert_array_equal(obs[-9:], np.concatenate(expected))
    with pytest.raises(ValueError, match="action_history"):
        HistoryFeatures.wrap(gym.make("QuadAttitude-v0"), action_history=-1)


def test_native_privileged_and_history_wrappers_match_per_env_wrappers():
    """PrivilegedObservation + HistoryFeatures(action_history) on the native VecEnv == the gym wrappers under
    DummyVecEnv, through autoresets (terminal observations included)."""
    from agents.asymmetric import N_PRIVILEGED
    from agents.config import Hyperparams, TrainConfig
    from agents.training import make_vec_env

    wrappers = [
        ("agents.wrappers.HistoryFeatures", {"integral_tau": 1.0, "fine_scale": 0.01, "action_history": 2}),
        ("agents.wrappers.ScaledAction", {"scale": 0.5}),
        ("agents.asymmetric.PrivilegedObservation", {}),
    ]
    hp = Hyperparams(env_wrapper=wrappers)
    envs = {}
    for vec in ("dummy", "native"):
        cfg = TrainConfig(vec=vec, scenario="train", env_overrides={"episode_seconds": 0.3})
        envs[vec] = make_vec_env(hp, cfg, 3, None)
        envs[vec].seed(5)
    obs = {k: v.reset() for k, v in envs.items()}
    assert obs["native"].shape == (3, OBS_DIM + 6 + 3 + 9 + 6 + N_PRIVILEGED)
    np.testing.assert_allclose(obs["dummy"], obs["native"], rtol=1e-6, atol=1e-6)
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(70):
        a = rng.uniform(-1, 1, size=(3, 3)).astype(np.float32)
        out = {k: v.step(a) for k, v in envs.items()}
        np.testing.assert_allclose(out["dummy"][0], out["native"][0], rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(out["dummy"][2], out["native"][2])
        for i in np.flatnonzero(out["dummy"][2]):
            dones += 1
            np.testing.assert_allclose(
                out["dummy"][3][i]["terminal_observation"],
                out["native"][3][i]["terminal_observation"],
                rtol=1e-5,
                atol=1e-5,
            )
    assert dones >= 3
    for v in envs.values():
        v.close()


def test_privileged_features_are_the_true_episode_draw():
    """The episode part of the privileged dims is the plant relative to nominal, the latencies, the biases."""
    from agents.asymmetric import PrivilegedObservation

    env = PrivilegedObservation.wrap(gym.make("QuadAttitude-v0", scenario="hard"))
    obs, _ = env.reset(seed=3)
    ep = env.unwrapped.episode_constants()
    p = env.unwrapped.scenario.params
    tail = obs[-16:]
    np.testing.assert_allclose(tail[:3], ep.plant.inertia[0] / np.asarray(p.inertia), rtol=1e-6)
    np.testing.assert_allclose(tail[3:7], ep.plant.thrust_coef[0] / p.thrust_coef, rtol=1e-6)
    assert tail[3:7].min() < 0.81  # hard fails one rotor to 60-80 % (times the ±10 % c_T spread)
    np.testing.assert_allclose(tail[8:10], ep.latency[0], rtol=1e-6)
    np.testing.assert_allclose(tail[10:], ep.sensor_bias[0], rtol=1e-6)
    obs, _, _, _, info = env.step(np.zeros(3, np.float32))
    step = obs[-25:-16]
    for j, key in enumerate(("angle_error", "rates", "disturbance_torque")):
        np.testing.assert_allclose(step[3 * j : 3 * j + 3], info[key], rtol=1e-6, atol=1e-9)
    assert np.abs(step[6:]).max() > 0


def test_asymmetric_actor_ignores_privileged_dims_and_critic_uses_them():
    import torch as th
    from gymnasium import spaces

    from agents.asymmetric import N_PRIVILEGED, AsymmetricActorCriticPolicy

    dim = OBS_DIM + N_PRIVILEGED
    box = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    policy = AsymmetricActorCriticPolicy(box, spaces.Box(-1, 1, (3,), np.float32), lambda _: 1e-3)
    assert policy.pi_features_extractor is not policy.vf_features_extractor
    th.manual_seed(0)
    with th.no_grad():
        policy.action_net.weight.normal_()
    obs = th.randn(5, dim)
    other = obs.clone()
    other[:, OBS_DIM:] = th.randn(5, N_PRIVILEGED) * 10
    with th.no_grad():
        np.testing.assert_array_equal(policy._predict(obs, True).numpy(), policy._predict(other, True).numpy())
        assert not th.allclose(policy.predict_values(obs), policy.predict_values(other))
        changed = obs.clone()
        changed[:, 0] += 1.0
        assert not th.equal(policy._predict(obs, True), policy._predict(changed, True))


def test_asymmetric_actor_has_a_plain_mean_action_that_ignores_the_privileged_dims():
    """MlpMeanAction covers the asymmetric actor (the export and the batch-invariant path read it): its first
    layer has zero weights on the privileged inputs and it gives the SB3 actor's deterministic action."""
    from types import SimpleNamespace

    import torch as th
    from gymnasium import spaces

    from agents.asymmetric import N_PRIVILEGED, AsymmetricActorCriticPolicy
    from agents.inference import MlpMeanAction

    dim = OBS_DIM + N_PRIVILEGED
    box = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    policy = AsymmetricActorCriticPolicy(box, spaces.Box(-1, 1, (3,), np.float32), lambda _: 1e-3,
                                         net_arch=dict(pi=[16, 16], vf=[16, 16]))  # fmt: skip
    th.manual_seed(0)
    with th.no_grad():
        policy.action_net.weight.normal_(std=0.3)
    mean = MlpMeanAction.from_model(SimpleNamespace(policy=policy))
    assert mean is not None and mean.obs_dim == dim
    assert not mean._layers[0][0][OBS_DIM:].any() and mean._layers[0][0][:OBS_DIM].any()
    obs = np.random.default_rng(0).normal(size=(6, dim)).astype(np.float32)
    with th.no_grad():
        expected = np.clip(policy._predict(th.as_tensor(obs), True).numpy(), -1, 1)  # as SB3's predict clips
    assert (np.abs(expected) < 1).sum() >= 6
    np.testing.assert_allclose(mean(obs), expected, atol=1e-5)
    obs[:, OBS_DIM:] *= 100
    np.testing.assert_allclose(mean(obs), expected, atol=1e-5)


def test_recurrent_agent_batched_equals_per_row():
    """RecurrentAgent.predict of a batch with per-row state == each row predicted alone; episode_start resets
    a row's LSTM and history memory."""
    import torch as th
    from sb3_contrib import RecurrentPPO

    from agents.recurrent import RecurrentAgent
    from agents.wrappers import HistoryFeatures, HistorySpec

    env = HistoryFeatures.wrap(gym.make("QuadAttitude-v0"), integral_tau=1.0, action_history=2)
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")
    with th.no_grad():
        for p in model.policy.action_net.parameters():
            p.normal_()
    spec = env.transforms[0].history
    agent = RecurrentAgent(
        model, history_alpha=spec.alpha, integral_lambda=spec.lam, action_history=spec.action_history
    )
    assert isinstance(spec, HistorySpec) and agent.stateful
    rng = np.random.default_rng(0)
    raw = rng.normal(scale=0.05, size=(6, 2, OBS_DIM)).astype(np.float32)
    raw[..., OBS_SLICES["time"]] = 0.01 * (1 + np.arange(6))[:, None, None]
    state, rows = None, [None, None]
    for t in range(6):
        start = np.array([t == 0, t in (0, 3)])
        batch, state = agent.predict(raw[t], state=state, episode_start=start, deterministic=True)
        for i in range(2):
            single, rows[i] = agent.predict(
                raw[t, i], state=rows[i], episode_start=start[i : i + 1], deterministic=True
            )
            np.testing.assert_allclose(batch[i], single, rtol=1e-5, atol=1e-6)
    assert not np.allclose(batch[0], batch[1])


def test_train_scenario_randomizes_what_the_suite_sweeps():
    s = make_scenario("train")
    d = s.disturbances
    assert s.reference.kind == "mix" and set(s.reference.mix_kinds) == {"random", "steps", "chirp"}
    assert d.latency.ranges() == ((0.0, 0.012), (0.0, 0.014))
    assert d.rotor_failure.enabled and d.rotor_failure.effectiveness == (0.5, 1.0)
    assert d.parameter_randomization.inertia == 0.35 and d.parameter_randomization.thrust_coef == 0.25
    assert d.gust.std == pytest.approx(tuple(3 * g for g in make_scenario("default").disturbances.gust.std))
    env = gym.make("QuadAttitude-v0", scenario="train")
    kinds = set()
    for seed in range(12):
        env.reset(seed=seed)
        ref = env.unwrapped.episode_constants().reference[0]
        kinds.add((ref[6 : 6 + 36].any(), ref[42:54].any(), ref[54:].any()))  # sines, chirp, steps table
    assert kinds == {(True, False, False), (False, True, False), (False, False, True)}


def test_max_wall_s_stops_training(tmp_path: Path):
    meta = train_meta(
        tmp_path / "run",
        *["--timesteps", "1000000", "--max-wall-s", "3", "--n-envs", "2", "--eval-freq", "0", "--no-progress"],
    )
    assert meta["num_timesteps"] < 1_000_000 and meta["wall_time_s"] < 60


def test_precision_bonus_is_zero_on_a_diverged_state():
    from agents.wrappers import precision_bonus

    err = np.array([[0.0, 0.0, 0.0], [0.01, -0.01, 0.0], [np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0]])
    # a few ulp (an array's np.exp against a scalar's may take different SIMD paths); the zeros stay exact (atol 0)
    bonus = precision_bonus(err, 0.02, 2.0)
    np.testing.assert_allclose(bonus, [2.0, 2.0 * np.exp(-1.0), 0.0, 0.0], rtol=4 * np.finfo(np.float64).eps, atol=0)


def test_precision_reward_floor_bounds_a_diverging_step():
    """A state spun up to divergence (full yaw torque) gives env rewards below the crash penalty; PrecisionReward's
    floor bounds the shaped reward at -100 (the same env stepped alongside shows the unbounded one)."""
    from agents.wrappers import PrecisionReward

    raw = gym.make("QuadAttitude-v0", scenario="train", max_tilt_deg=89.9)
    env = PrecisionReward.wrap(gym.make("QuadAttitude-v0", scenario="train", max_tilt_deg=89.9))
    raw.reset(seed=0)
    env.reset(seed=0)
    raw_rewards, shaped = [], []
    for _ in range(400):
        a = np.array([0.0, 0.0, 1.0], np.float32)
        _, r_raw, *_ = raw.step(a)
        _, r, term, trunc, _ = env.step(a)
        raw_rewards.append(r_raw)
        shaped.append(r)
        if term or trunc:
            break
    assert min(raw_rewards) < -100.0 and min(shaped) == -100.0
    with pytest.raises(ValueError, match="floor"):
        PrecisionReward.wrap(gym.make("QuadAttitude-v0"), floor=0.0)


def test_warm_start_absorbs_an_action_scale_change_exactly(tmp_path: Path):
    """warm_start from a ScaledAction(0.2) agent into a ScaledAction(0.4) run: same weights except the action
    layer and std, halved, so 0.4 · u_new == 0.2 · u_old for every observation."""
    import torch as th
    from stable_baselines3 import PPO

    from agents.residual import ZeroInitMlpPolicy
    from agents.warm_start import warm_start
    from agents.wrappers import HistoryFeatures, ScaledAction

    def make(scale):
        return ScaledAction.wrap(HistoryFeatures.wrap(gym.make("QuadAttitude-v0"), integral_tau=1.0), scale=scale)

    src = PPO(ZeroInitMlpPolicy, make(0.2), n_steps=16, batch_size=16, seed=0, device="cpu")
    th.manual_seed(1)
    with th.no_grad():
        src.policy.action_net.weight.normal_()
        src.policy.action_net.bias.normal_()
    src.save(tmp_path / "model.zip")
    wrappers = [
        ("agents.wrappers.HistoryFeatures", {"integral_tau": 1.0}),
        ("agents.wrappers.ScaledAction", {"scale": 0.4}),
    ]
    (tmp_path / "meta.json").write_text(json.dumps({"env_wrapper": [["agents.wrappers.ScaledAction", {"scale": 0.2}]]}))
    new = PPO(ZeroInitMlpPolicy, make(0.4), n_steps=16, batch_size=16, seed=5, device="cpu")
    record = warm_start(new, tmp_path, wrappers)
    assert record["action_scale"] == [0.2, 0.4]
    obs = th.randn(7, new.observation_space.shape[0])
    with th.no_grad():
        u_old, u_new = src.policy._predict(obs, True), new.policy._predict(obs, True)
        np.testing.assert_allclose(0.4 * u_new.numpy(), 0.2 * u_old.numpy(), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(new.policy.log_std.numpy(), src.policy.log_std.numpy() + np.log(0.5), rtol=1e-6)
        np.testing.assert_array_equal(new.policy.predict_values(obs).numpy(), src.policy.predict_values(obs).numpy())
