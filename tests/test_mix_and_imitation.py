"""Scenario mixtures for training (``ScenarioMixVecEnv``, ``--mix``) and the imitation warm start."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from script_runs import recipe_file, run_script, train_meta

import quad_attitude_env  # noqa: F401
from quad_attitude_env import make_scenario
from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv, ScenarioMixVecEnv


def test_mix_equals_its_blocks_run_alone():
    """Env i of a default(2) + train(3) mix is env i of the block run alone with the same seeds: the same
    observations, rewards and dones every step, through autoresets (1.2 episodes of 1 s)."""
    kw = {"episode_seconds": 1.0}
    mix = ScenarioMixVecEnv(
        [QuadAttitudeSB3VecEnv(2, scenario="default", **kw), QuadAttitudeSB3VecEnv(3, scenario="train", **kw)]
    )
    alone_d = QuadAttitudeSB3VecEnv(2, scenario="default", **kw)
    alone_t = QuadAttitudeSB3VecEnv(5, scenario="train", **kw)  # seeds 7..11; rows 2..4 carry seeds 9..11
    for v in (mix, alone_d, alone_t):
        v.seed(7)
    obs, od, ot = mix.reset(), alone_d.reset(), alone_t.reset()
    np.testing.assert_array_equal(obs, np.concatenate([od, ot[2:]]))
    rng = np.random.default_rng(0)
    dones_seen = 0
    for _ in range(120):
        act = rng.uniform(-0.05, 0.05, (5, 3)).astype(np.float32)
        mix.step_async(act)
        alone_d.step_async(act[:2])
        alone_t.step_async(np.concatenate([act[:2], act[2:]]))
        o, r, d, infos = mix.step_wait()
        o1, r1, d1, _ = alone_d.step_wait()
        o2, r2, d2, _ = alone_t.step_wait()
        np.testing.assert_array_equal(o, np.concatenate([o1, o2[2:]]))
        np.testing.assert_array_equal(r, np.concatenate([r1, r2[2:]]))
        np.testing.assert_array_equal(d, np.concatenate([d1, d2[2:]]))
        dones_seen += int(d.sum())
        assert all(("terminal_observation" in infos[i]) == bool(d[i]) for i in range(5))
    assert dones_seen >= 5
    assert mix.get_attr("scenario")[0].name == "default"
    with pytest.raises(ValueError, match="span several"):
        mix.env_method("episode_constants", indices=[1, 2])


def test_mix_episode_constants_are_each_blocks_rows_and_feed_the_privileged_critic():
    """A default(2) + hard(3) mix's episode constants are each block's own rows in env order, and
    PrivilegedObservation over the mix gives every env its own episode's draw (the hard rows a weak rotor)."""
    from agents.asymmetric import N_PRIVILEGED, episode_features
    from agents.config import Hyperparams, TrainConfig
    from agents.training import make_vec_env

    blocks = [QuadAttitudeSB3VecEnv(2, scenario="default"), QuadAttitudeSB3VecEnv(3, scenario="hard"),
              QuadAttitudeSB3VecEnv(1, scenario="default", reference={"kind": "steps"})]  # fmt: skip
    mix = ScenarioMixVecEnv(blocks)
    mix.seed(4)
    mix.reset()
    ep, parts = mix.episode_constants(), [b.episode_constants() for b in blocks]
    for field in ("inertia", "motor_tau", "thrust_coef", "drag_coef"):
        joined = np.concatenate([getattr(p.plant, field) for p in parts])
        np.testing.assert_array_equal(getattr(ep.plant, field), joined)
    np.testing.assert_array_equal(ep.plant.rotor_x, parts[0].plant.rotor_x)
    np.testing.assert_array_equal(ep.latency, np.concatenate([p.latency for p in parts]))
    np.testing.assert_array_equal(ep.key, np.concatenate([p.key for p in parts]))
    widths = [p.reference.shape[1] for p in parts]
    assert widths[2] > widths[0] and ep.reference.shape == (6, widths[2])  # steps pack wider rows: NaN-padded
    np.testing.assert_array_equal(ep.reference[:2, : widths[0]], parts[0].reference)
    assert np.isnan(ep.reference[:5, widths[0] :]).all()
    np.testing.assert_array_equal(ep.reference[5:], parts[2].reference)
    some = mix.episode_constants([5, 0, 3])  # rows in any order, each decoded by its own block
    np.testing.assert_array_equal(some.plant.inertia, ep.plant.inertia[[5, 0, 3]])
    np.testing.assert_array_equal(some.latency, ep.latency[[5, 0, 3]])
    np.testing.assert_array_equal(some.reference, ep.reference[[5, 0, 3]])
    assert some.reference.shape[1] == widths[2]

    hp = Hyperparams(env_wrapper=[("agents.asymmetric.PrivilegedObservation", {})])
    venv = make_vec_env(hp, TrainConfig(vec="native", mix=["hard:3"]), 5, None)
    venv.seed(4)
    obs = venv.reset()
    expected = episode_features(ep, make_scenario("default"))[:5]  # the same seeds: the first 5 rows
    np.testing.assert_allclose(obs[:, -16:], expected, rtol=1e-6)
    assert obs[:2, -16 + 3 : -16 + 7].min() > 0.85 and obs[2:, -16 + 3 : -16 + 7].min(axis=1).max() < 0.81
    assert obs.shape[1] == blocks[0].observation_space.shape[0] + N_PRIVILEGED
    venv.close()


def test_mix_kwargs_apply_to_the_mix_blocks_only():
    from agents.config import TrainConfig, read_hyperparams
    from agents.training import make_vec_env

    latency = {"actuation_s": [0.0, 0.025], "sensing_s": [0.0, 0.008]}
    cfg = TrainConfig(
        hyperparams="ppo",
        scenario="default",
        mix=["train:3", "default:1"],
        mix_overrides=[{"disturbances": {"latency": latency}}, {}],
    )
    venv = make_vec_env(read_hyperparams("ppo"), cfg, 6, None)
    while not isinstance(venv, ScenarioMixVecEnv):
        venv = venv.venv
    (primary, n1), (mixed, n2), (third, n3) = [(b.venv.scenario, b.num_envs) for b in venv.blocks]
    assert (primary.name, n1, mixed.name, n2, third.name, n3) == ("default", 2, "train", 3, "default", 1)
    assert third == primary
    got = mixed.disturbances.latency
    assert (tuple(got.actuation_s), tuple(got.sensing_s)) == ((0.0, 0.025), (0.0, 0.008))
    assert primary.disturbances.latency == make_scenario("default").disturbances.latency
    assert mixed.disturbances.rotor_failure == make_scenario("train").disturbances.rotor_failure


def test_mix_rejects_blocks_a_policy_could_not_share():
    with pytest.raises(ValueError, match="scenario.dt"):
        ScenarioMixVecEnv([QuadAttitudeSB3VecEnv(1), QuadAttitudeSB3VecEnv(1, control_hz=200.0)])
    with pytest.raises(ValueError, match="scenario.params"):
        ScenarioMixVecEnv([QuadAttitudeSB3VecEnv(1), QuadAttitudeSB3VecEnv(1, params={"mass": 1.5})])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--mix", "train"], "SCENARIO:N"),
        (["--mix", "nowhere:2"], "SCENARIO:N"),
        (["--mix", "train:0"], "SCENARIO:N"),
        (["--mix", "train:8"], "leave at least one"),
        (["--mix", "train:2", "--vec", "dummy"], "--vec native"),
        (["--imitate", "pid", "--init-from", "ppo"], "--imitate and --init-from"),
        (["--mix-kwargs", '{"episode_seconds": 1}'], "give --mix too"),
        (["--imitate", "pid", "--algo", "sac", "--hyperparams", "sac"], "--algo sac"),
        (["--mix", "train:1", "train:1", "--mix-kwargs", "{}", "{}", "{}"], "one per entry (2), got 3"),
    ],
)
def test_bad_mix_or_imitation_flags_fail_before_any_work(tmp_path: Path, args, message):
    out = tmp_path / "run"
    proc = run_script("train_ppo.py", "--out", str(out), *args)
    assert proc.returncode == 2 and message in proc.stderr
    assert not (out / "meta.json").exists()


def test_imitation_alone_flies_close_to_the_teacher():
    """After DAgger on default (2 rounds × 16k steps, no PPO update), the student flies fresh episodes (seeds
    500, 501) without a crash and within 2× the PID's RMSE; the untrained policy it started from does not."""
    import gymnasium as gym
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.imitation import imitate
    from agents.loading import agent_class
    from agents.residual import make_base
    from agents.wrappers import HistoryFeatures
    from quad_attitude_env.metrics import episode_metrics
    from quad_attitude_env.rollout import rollout

    th.manual_seed(0)
    features = {"integral_tau": 1.0, "fine_scale": 0.01}
    venv = VecNormalize(HistoryFeatures.wrap_vec(QuadAttitudeSB3VecEnv(8), **features), gamma=0.98)
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=64, gamma=0.98, seed=0, device="cpu")
    env = HistoryFeatures.wrap(gym.make("QuadAttitude-v0"), **features)
    raw = gym.make("QuadAttitude-v0").unwrapped
    pid = make_base(raw, "pid", "tuned")

    def scores(policy, on):
        rows = [episode_metrics(rollout(policy, on, seed)) for seed in (500, 501)]
        return np.array([r["rmse_mean_deg"] for r in rows]), sum(r["terminated"] for r in rows)

    untrained, _ = scores(agent_class("PPO")(model, None), env)
    record = imitate(model, "pid", "tuned", steps=16_000, rounds=2, seed=0)
    assert record["rounds"] == 2 and len(record["action_mse"]) == 2
    student, crashes = scores(agent_class("PPO")(model, venv.obs_rms, venv.clip_obs, venv.epsilon), env)
    teacher, _ = scores(pid, raw)
    assert crashes == 0 and np.all(student < 2 * teacher), (student, teacher)
    assert np.all(untrained > 5 * teacher), untrained


def test_residual_imitating_its_own_base_learns_no_correction():
    """In a residual run the label is the correction (teacher − base)/β: with the base as the teacher it is 0."""
    import torch as th
    from stable_baselines3 import PPO

    from agents.imitation import imitate
    from agents.residual import ResidualWrapper

    venv = ResidualWrapper.wrap_vec(QuadAttitudeSB3VecEnv(2), base="pid", base_params="tuned", beta=0.1)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, seed=0, device="cpu")
    record = imitate(model, "pid", "tuned", steps=2000, rounds=1, seed=0)
    assert record["action_mse"][0] < 1e-4
    obs = th.as_tensor(venv.reset())
    with th.no_grad():
        assert float(model.policy._predict(obs, True).abs().max()) < 0.02


def test_imitation_is_recorded_and_counted_in_the_wall_time(tmp_path: Path):
    meta = train_meta(
        tmp_path / "run",
        *["--hyperparams", "ppo_imitation", "--mix", "train:1", "--n-envs", "2", "--imitate", "pid"],
        *["--imitate-steps", "400", "--timesteps", "1024", "--eval-freq", "0", "--no-progress"],
    )
    assert meta["imitation"]["teacher"] == "pid" and meta["imitation"]["steps_per_round"] == 400
    assert meta["wall_time_s"] >= meta["imitation"]["wall_s"] > 0
    assert meta["config"]["mix"] == ["train:1"]


def test_the_file_sets_scenario_algo_and_mix_unless_a_flag_is_given(tmp_path):
    from agents.config import TrainConfig, read_hyperparams, resolve

    path = tmp_path / "hp.yml"
    path.write_text(
        "QuadAttitude-v0:\n  env_kwargs: {scenario: train}\n  algo: sac\n  mix: ['hard:2']\n"
        "  mix_kwargs: [{episode_seconds: 2}]\n  n_envs: 4\n  policy: MlpPolicy\n"
    )
    hp = read_hyperparams(path)
    assert "algo" not in hp.algo_kwargs and "mix" not in hp.algo_kwargs and "mix_kwargs" not in hp.algo_kwargs
    cfg = resolve(TrainConfig(hyperparams=str(path)), hp)
    expected = ("train", "sac", ["hard:2"], [{"episode_seconds": 2}])
    assert (cfg.scenario, cfg.algo, cfg.mix, cfg.mix_overrides) == expected
    cfg = resolve(TrainConfig(hyperparams=str(path), scenario="default", algo="ppo", mix=["train:1"]), hp)
    assert (cfg.scenario, cfg.algo, cfg.mix, cfg.mix_overrides) == ("default", "ppo", ["train:1"], [])
    assert resolve(TrainConfig(hyperparams="ppo_imitation"), read_hyperparams("ppo_imitation")).scenario == "default"
    path.write_text("QuadAttitude-v0:\n  algo: dqn\n")
    with pytest.raises(ValueError, match="algo must be one of"):
        read_hyperparams(path)


def test_the_recipe_sets_the_imitation_and_refuses_unknown_settings(tmp_path: Path):
    from agents.config import read_hyperparams

    path = recipe_file(tmp_path / "deeper.yml", "ppo_imitation", imitation={"rounds": 3, "epochs": 2})
    meta = train_meta(
        tmp_path / "run",
        *["--hyperparams", str(path), "--mix", "train:1", "--n-envs", "2", "--imitate", "pid"],
        *["--imitate-steps", "256", "--timesteps", "512", "--eval-freq", "0", "--no-progress"],
    )
    assert meta["imitation"]["rounds"] == 3 and len(meta["imitation"]["action_mse"]) == 3
    recipe_file(path, "ppo_imitation", imitation={"round": 3})
    with pytest.raises(ValueError, match=r"imitation must be a mapping with keys from \['rounds'"):
        read_hyperparams(path)
