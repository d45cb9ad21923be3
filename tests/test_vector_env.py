"""The native vector env: exact equivalence with the single env, autoreset modes, time limits, make_vec."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

STEP_KEYS = ("euler", "rates", "quaternion", "angle_error", "torque", "rotor_rpm", "disturbance_torque", "time")


def _actions(rng, t, n):
    """Mostly gentle actions with bursts of aggressive ones, so that some envs tilt and autoreset."""
    scale = 0.3 if t % 60 < 45 else 2.0
    return rng.uniform(-scale, scale, (n, 3))


def _single_rollouts(seeds, actions, scenario="default", **kw):
    """Per-env rollouts of the single env under NEXT_STEP semantics (action ignored on the reset step)."""
    out = []
    for i, s in enumerate(seeds):
        env = gym.make("QuadAttitude-v0", scenario=scenario, **kw)
        obs, info = env.reset(seed=s)
        rows = [(obs, 0.0, False, False, info)]
        done = False
        for a in actions:
            if done:
                obs, info = env.reset()
                rows.append((obs, 0.0, False, False, info))
                done = False
            else:
                obs, r, te, tr, info = env.step(a[i])
                rows.append((obs, r, te, tr, info))
                done = te or tr
        out.append(rows)
    return out


@pytest.mark.parametrize("scenario", ["default", "hard"])
def test_vector_env_reproduces_single_env_exactly_through_autoresets(scenario):
    seeds = [3, 11, 12, 40]
    rng = np.random.default_rng(0)
    actions = [_actions(rng, t, len(seeds)) for t in range(150)]
    ref = _single_rollouts(seeds, actions, scenario)
    venv = QuadAttitudeVectorEnv(len(seeds), scenario=scenario)
    obs, infos = venv.reset(seed=seeds)
    for i in range(len(seeds)):
        np.testing.assert_array_equal(obs[i], ref[i][0][0])
        assert infos["fingerprint"][i] == ref[i][0][4]["fingerprint"]
    n_resets = 0
    for t, a in enumerate(actions, start=1):
        obs, rew, term, trunc, infos = venv.step(a)
        for i in range(len(seeds)):
            o, r, te, tr, info = ref[i][t]
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and term[i] == te and trunc[i] == tr
            if "fingerprint" in info:  # the autoreset step
                n_resets += 1
                assert infos["_fingerprint"][i] and infos["fingerprint"][i] == info["fingerprint"]
                assert not infos["_euler"][i]
            else:
                assert infos["_euler"][i]
                for key in STEP_KEYS:
                    np.testing.assert_array_equal(infos[key][i], info[key])
                for key in ("alive", "tracking", "rate", "effort", "smoothness", "crash"):
                    assert infos[f"reward/{key}"][i] == info[f"reward/{key}"]
                if te:
                    assert infos["termination"][i] == info["termination"]
    assert n_resets >= 2


def test_int_seed_means_seed_plus_i_and_unseeded_reset_continues_streams():
    venv = QuadAttitudeVectorEnv(3)
    _, a = venv.reset(seed=100)
    _, b = venv.reset()
    single = gym.make("QuadAttitude-v0")
    for i in range(3):
        assert a["fingerprint"][i] == single.reset(seed=100 + i)[1]["fingerprint"]
        assert b["fingerprint"][i] == single.reset()[1]["fingerprint"]


def test_same_step_autoreset_gives_final_obs_and_info():
    n = 3
    venv = QuadAttitudeVectorEnv(n, autoreset_mode=AutoresetMode.SAME_STEP, episode_seconds=0.05)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    single = gym.make("QuadAttitude-v0", episode_seconds=0.05)
    obs, _ = venv.reset(seed=7)
    for _ in range(5):
        obs, rew, term, trunc, infos = venv.step(np.zeros((n, 3)))
    assert trunc.all() and not term.any()
    for i in range(n):
        o, _ = single.reset(seed=7 + i)
        for _ in range(5):
            o, r, te, tr, info = single.step(np.zeros(3))
        assert tr
        np.testing.assert_array_equal(infos["final_obs"][i], o)
        np.testing.assert_array_equal(infos["final_info"]["euler"][i], info["euler"])
        assert infos["final_info"]["time"][i] == info["time"] and infos["time"][i] == 0.0
        np.testing.assert_array_equal(obs[i], single.reset()[0])  # the next episode's first observation
    assert infos["_final_obs"].all()


def test_make_vec_vector_entry_point_and_max_episode_steps():
    envs = gym.make_vec("QuadAttitude-v0", num_envs=4, vectorization_mode="vector_entry_point", max_episode_steps=7)
    assert isinstance(envs.unwrapped, QuadAttitudeVectorEnv)
    assert isinstance(envs.metadata["autoreset_mode"], AutoresetMode)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 19) and obs.dtype == np.float32
    assert envs.observation_space.contains(obs)
    for t in range(7):
        obs, rew, term, trunc, _ = envs.step(np.zeros((4, 3), dtype=np.float32))
        assert trunc.all() == (t == 6)
    obs, rew, term, trunc, infos = envs.step(np.zeros((4, 3)))  # NEXT_STEP: the reset step
    assert not trunc.any() and (rew == 0).all() and infos["_fingerprint"].all()
    envs = gym.make_vec("QuadAttitude-v0", num_envs=2, vectorization_mode="vector_entry_point", scenario="seed")
    assert envs.unwrapped.scenario.name == "seed"


def test_time_limit_of_the_scenario_truncates():
    venv = QuadAttitudeVectorEnv(2, episode_seconds=0.03)
    venv.reset(seed=1)
    truncs = [venv.step(np.zeros((2, 3)))[3].copy() for _ in range(3)]
    assert not truncs[0].any() and not truncs[1].any() and truncs[2].all()


def test_disabled_autoreset_and_reset_mask():
    venv = QuadAttitudeVectorEnv(2, autoreset_mode="disabled", episode_seconds=0.02)
    obs0, _ = venv.reset(seed=5)
    venv.step(np.zeros((2, 3)))
    _, _, _, trunc, _ = venv.step(np.zeros((2, 3)))
    assert trunc.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(np.zeros((2, 3)))
    obs, infos = venv.reset(options={"reset_mask": np.array([True, True])})
    assert infos["_fingerprint"].all()
    venv.step(np.zeros((2, 3)))
    obs, infos = venv.reset(options={"reset_mask": np.array([False, True])})
    assert infos["fingerprint"][0] is None and infos["time"][0] == pytest.approx(0.01)


def test_bad_actions_raise():
    venv = QuadAttitudeVectorEnv(2)
    with pytest.raises(RuntimeError):
        venv.step(np.zeros((2, 3)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    obs, *_ = venv.step(np.full((2, 3), 5.0))  # clipped, like the single env
    assert (obs[:, 15:18] == 1.0).all()


# ---- the SB3 adapter -------------------------------------------------------------------------------------
def test_sb3_adapter_matches_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv

    n, kw = 3, {"episode_seconds": 0.3}
    dummy = DummyVecEnv([lambda: gym.make("QuadAttitude-v0", **kw) for _ in range(n)])
    native = QuadAttitudeSB3VecEnv(n, info_keys=("euler", "reward/tracking"), **kw)
    assert native.get_attr("dt") == [0.01] * n and native.env_is_wrapped(gym.Wrapper) == [False] * n
    dummy.seed(21)
    native.seed(21)
    np.testing.assert_array_equal(dummy.reset(), native.reset())
    assert [i["fingerprint"] for i in dummy.reset_infos] == [i["fingerprint"] for i in native.reset_infos]
    rng = np.random.default_rng(1)
    n_done = 0
    for t in range(70):
        a = _actions(rng, t, n).astype(np.float32)
        o1, r1, d1, i1 = dummy.step(a)
        o2, r2, d2, i2 = native.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for e in range(n):
            np.testing.assert_array_equal(i1[e]["euler"], i2[e]["euler"])
            assert i1[e]["reward/tracking"] == i2[e]["reward/tracking"]
            if d1[e]:
                n_done += 1
                np.testing.assert_array_equal(i1[e]["terminal_observation"], i2[e]["terminal_observation"])
                assert i1[e]["TimeLimit.truncated"] == i2[e]["TimeLimit.truncated"]
                assert dummy.reset_infos[e]["fingerprint"] == native.reset_infos[e]["fingerprint"]
    assert n_done >= 3


def test_sb3_ppo_learns_on_the_adapter():
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv

    venv = VecMonitor(QuadAttitudeSB3VecEnv(4, episode_seconds=0.2))
    venv.seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a shared 2-core machine: more threads spin and crawl
    try:
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(256)
    finally:
        torch.set_num_threads(threads)
    assert len(model.ep_info_buffer) > 0
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4, 3)


def test_fingerprints_can_be_switched_off():
    venv = QuadAttitudeVectorEnv(2, fingerprints=False, episode_seconds=0.01)
    _, infos = venv.reset(seed=0)
    assert "fingerprint" not in infos and infos["_torque_scale"].all()
    venv.step(np.zeros((2, 3)))
    *_, infos = venv.step(np.zeros((2, 3)))
    assert "fingerprint" not in infos and infos["_torque_scale"].all()


def test_gymnasium_vector_wrappers_and_fresh_returned_arrays():
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    envs = RecordEpisodeStatistics(QuadAttitudeVectorEnv(3, episode_seconds=0.05))
    obs0, _ = envs.reset(seed=0)
    kept = obs0.copy()
    episodes = 0
    for _ in range(11):  # two 5-step episodes (NEXT_STEP: the 6th step resets)
        obs, rew, term, trunc, infos = envs.step(np.zeros((3, 3)))
        assert obs is not obs0
        episodes += int(infos.get("_episode", np.zeros(3, bool)).sum())
    np.testing.assert_array_equal(obs0, kept)  # returned observations are never overwritten later
    assert episodes == 6 and infos["episode"]["l"].tolist() == [5, 5, 5]


def test_numpy_backend_vectorized_rows_equal_the_single_env_exactly():
    """With the numpy backend a batch of more than kernel.SCALAR_ROWS rows runs as array operations and
    the single env as scalar ones: still the same numbers."""
    from quad_attitude_env import kernel

    n = kernel.SCALAR_ROWS + 4
    venv = QuadAttitudeVectorEnv(n, scenario="hard", backend="numpy")
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(2)
    actions = [_actions(rng, t, n) for t in range(60)]
    rows = [obs]
    for a in actions:
        rows.append(venv.step(a)[:4])
    for i in (0, n - 1):
        env = gym.make("QuadAttitude-v0", scenario="hard")
        env.unwrapped.task.backend = "numpy"
        o, _ = env.reset(seed=i)
        np.testing.assert_array_equal(rows[0][i], o)
        for t, a in enumerate(actions, start=1):
            o, r, te, tr, _ = env.step(a[i])
            np.testing.assert_array_equal(rows[t][0][i], o)
            assert rows[t][1][i] == r and rows[t][2][i] == te
            if te or tr:
                break
