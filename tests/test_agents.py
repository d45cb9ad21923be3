"""PPO agents: training script end to end (tiny budget), checkpoints and resume, save/load round trip, the
shipped model. Default run takes ~30 s (two tiny training runs through the script)."""

from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401
from agents import BUILTIN, PRETRAINED_DIR, load_agent
from agents.config import LinearSchedule, read_hyperparams

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "--scenario",
    "default",
    "--n-envs",
    "2",
    "--env-kwargs",
    '{"episode_seconds": 1}',
    "--eval-freq",
    "1024",
    "--eval-episodes",
    "1",
    "--checkpoint-freq",
    "1024",
    "--no-progress",
]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train_ppo.py"), *args],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ppo") / "run"
    proc = _run("--timesteps", "2048", "--seed", "3", "--out", str(out), *TINY)
    (out / "stdout.txt").write_text(proc.stdout)
    return out


def test_script_end_to_end(tiny_run: Path):
    for name in ("model.zip", "vecnormalize.pkl", "meta.json", "learning_curve.csv", "checkpoints/latest.json"):
        assert (tiny_run / name).exists(), name
    meta = json.loads((tiny_run / "meta.json").read_text())
    assert meta["num_timesteps"] == 2048 and meta["seed"] == 3 and meta["kind"] == "ppo"
    final = [line for line in (tiny_run / "stdout.txt").read_text().splitlines() if line.startswith("final evaluation")]
    assert len(final) == 1 and "trained " in final[0] and "pid " in final[0] and "trained − pid" in final[0]
    assert "train_ppo.py" in meta["command"] and meta["git"]["commit"]
    assert any((tiny_run / "tb").rglob("events.out.tfevents*"))
    curve = (tiny_run / "learning_curve.csv").read_text().splitlines()
    assert curve[0].startswith("timesteps") and len(curve) >= 3
    latest = json.loads((tiny_run / "checkpoints" / "latest.json").read_text())
    assert latest["num_timesteps"] == 2048


def test_resume_continues_step_count(tiny_run: Path, tmp_path: Path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    proc = _run("--timesteps", "3072", "--seed", "3", "--out", str(run), "--resume", *TINY)
    assert "resuming from" in proc.stdout and "2048" in proc.stdout
    meta = json.loads((run / "meta.json").read_text())
    assert meta["num_timesteps"] == 3072
    assert json.loads((run / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 3072


def test_save_load_round_trip(tiny_run: Path):
    """load_agent (raw observations in) == the saved SB3 model fed with the training wrappers' observations,
    normalized by the saved VecNormalize (and actions scaled as in training): exactly on the torch path, to
    float32 rounding on the float64 ``mean_action`` path that ``predict`` uses."""
    from stable_baselines3 import PPO

    from agents.wrappers import HistoryFeatures

    agent = load_agent(tiny_run)
    exact_path = agent.mean_action
    assert exact_path is not None
    model = PPO.load(tiny_run / "model.zip", device="cpu")
    with open(tiny_run / "vecnormalize.pkl", "rb") as f:
        vn = pickle.load(f)
    wrappers = dict(agent.meta["env_wrapper"])
    scale = np.asarray(wrappers["agents.wrappers.ScaledAction"]["scale"])
    assert "agents.wrappers.HistoryFeatures" in wrappers
    env = HistoryFeatures.wrap(
        gym.make("QuadAttitude-v0", episode_seconds=1), **wrappers["agents.wrappers.HistoryFeatures"]
    )
    feat, _ = env.reset(seed=0)
    state, start, batch = None, np.array([True]), []
    for _ in range(20):
        obs = feat[:19]
        agent.mean_action = None
        a, _ = agent.predict(obs, state=state, episode_start=start, deterministic=True)
        agent.mean_action = exact_path
        ref, _ = model.predict(vn.normalize_obs(feat), deterministic=True)
        np.testing.assert_array_equal(a, np.clip(scale * ref, -1, 1).astype(np.float32))
        a, state = agent.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.array([False])
        np.testing.assert_allclose(a, np.clip(scale * ref, -1, 1), rtol=0, atol=1e-6)
        assert a.dtype == np.float32 and a.shape == (3,) and env.action_space.contains(a)
        batch.append(obs)
        feat, *_ = env.step(a)
    again = load_agent(tiny_run / "model.zip")
    b1, s1 = agent.predict(np.stack(batch), deterministic=True)
    b2, s2 = again.predict(np.stack(batch), deterministic=True)
    assert b1.shape == (20, 3)
    np.testing.assert_array_equal(b1, b2)
    np.testing.assert_array_equal(s1, s2)


def test_hyperparams_file_parses():
    hp = read_hyperparams("ppo")
    assert hp.n_envs >= 1 and hp.normalize is not None and "policy" in hp.algo_kwargs
    assert isinstance(hp.algo_kwargs["policy_kwargs"], dict)
    assert LinearSchedule(2.0)(0.25) == 0.5


def test_unknown_builtin_raises():
    with pytest.raises(FileNotFoundError):
        load_agent("no_such_agent_here")


@pytest.mark.skipif(not (PRETRAINED_DIR / f"{BUILTIN['ppo']}.zip").exists(), reason="no shipped PPO model yet")
def test_shipped_model_keeps_upright():
    agent = load_agent("ppo")
    meta = json.loads((PRETRAINED_DIR / f"{BUILTIN['ppo']}.json").read_text())
    assert meta["num_timesteps"] > 0 and meta["command"] and "eval" in meta
    env = gym.make("QuadAttitude-v0", scenario="default", episode_seconds=3)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        a, _ = agent.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(a)
        assert not terminated
        done = truncated
    assert np.max(np.abs(np.rad2deg(info["euler"][:2]))) < 45


@pytest.mark.slow
def test_rl_zoo3_trains_with_our_file(tmp_path: Path):
    subprocess.run(
        [
            sys.executable,
            "-m",
            "rl_zoo3.train",
            "--algo",
            "ppo",
            "--env",
            "QuadAttitude-v0",
            "--gym-packages",
            "quad_attitude_env",
            "-conf",
            str(ROOT / "agents/hyperparams/ppo.yml"),
            "-n",
            "4096",
            "--log-folder",
            str(tmp_path),
            "--eval-freq",
            "-1",
            "--seed",
            "0",
        ],
        cwd=ROOT,
        check=True,
        timeout=600,
    )
    assert list(tmp_path.rglob("QuadAttitude-v0.zip"))


@pytest.mark.parametrize("integral_tau, fine_scale, delta_rates", [(None, None, True), (0.5, 0.01, False)])
def test_native_vec_wrappers_match_per_env_wrappers(integral_tau, fine_scale, delta_rates):
    """HistoryFeatures/ScaledAction/ResidualWrapper on the native VecEnv == the gym wrappers under DummyVecEnv."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.config import Hyperparams, TrainConfig
    from agents.training import make_vec_env

    wrappers = [
        ("agents.residual.ResidualWrapper", {"base": "pid", "base_params": "hand", "beta": 0.2}),
        (
            "agents.wrappers.HistoryFeatures",
            {"integral_tau": integral_tau, "fine_scale": fine_scale, "delta_rates": delta_rates},
        ),
        ("agents.wrappers.ScaledAction", {"scale": 0.5}),
        ("agents.wrappers.PrecisionReward", {"sigma": 0.02, "weight": 1.0}),
    ]
    hp = Hyperparams(env_wrapper=wrappers)
    envs = {}
    for vec in ("dummy", "native"):
        cfg = TrainConfig(vec=vec, env_overrides={"episode_seconds": 0.3})
        envs[vec] = make_vec_env(hp, cfg, 3, None)
        envs[vec].seed(7)
    assert isinstance(envs["dummy"], DummyVecEnv)
    obs = {k: v.reset() for k, v in envs.items()}
    np.testing.assert_allclose(obs["dummy"], obs["native"], atol=1e-6)
    assert obs["dummy"].shape == (3, 19 + 3 + 6 + (3 + 9 if integral_tau else 0) - (0 if delta_rates else 3))
    rng = np.random.default_rng(0)
    for _ in range(70):  # several autoresets
        a = rng.uniform(-1, 1, size=(3, 3)).astype(np.float32)
        out = {k: v.step(a) for k, v in envs.items()}
        np.testing.assert_allclose(out["dummy"][0], out["native"][0], atol=1e-5)
        np.testing.assert_allclose(out["dummy"][1], out["native"][1], rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(out["dummy"][2], out["native"][2])
        for i in np.flatnonzero(out["dummy"][2]):
            np.testing.assert_allclose(
                out["dummy"][3][i]["terminal_observation"], out["native"][3][i]["terminal_observation"], atol=1e-5
            )
    for v in envs.values():
        v.close()


def test_ship_writes_model_stats_provenance_and_curve(tiny_run: Path, tmp_path: Path):
    from quad_attitude_env.evaluation.shipping import ship

    ship(tiny_run, "tiny", episodes=2, dest=tmp_path, baselines=("pid",))
    for suffix in (".zip", "_vecnormalize.pkl", ".json", "_learning_curve.png", "_learning_curve.csv"):
        assert (tmp_path / f"tiny{suffix}").exists(), suffix
    meta = json.loads((tmp_path / "tiny.json").read_text())
    ev = meta["eval"]["default"]
    assert set(ev["policies"]) == {"tiny", "pid"} and "tiny - pid" in ev["paired"]
    assert len(ev["policies"]["tiny"]["per_episode_rmse_mean_deg"]) == 2
    agent = load_agent(tmp_path / "tiny.zip")
    assert agent.history_alpha is not None and agent.action_scale is not None


def test_reevaluate_replaces_the_shipped_evaluation(tiny_run: Path, tmp_path: Path):
    from quad_attitude_env.evaluation.shipping import reevaluate, ship

    ship(tiny_run, "tiny", episodes=2, dest=tmp_path, baselines=("pid",))
    model = (tmp_path / "tiny.zip").read_bytes()
    ev = reevaluate("tiny", scenarios=("hard",), episodes=2, dest=tmp_path)
    meta = json.loads((tmp_path / "tiny.json").read_text())
    assert meta["eval"] == json.loads(json.dumps(ev)) and set(ev) == {"default", "hard"}
    assert set(ev["hard"]["policies"]) == {"tiny", "pid", "ppn_pi_tuned", "ppn_pi"}
    assert (tmp_path / "tiny.zip").read_bytes() == model


class _EchoModel:
    """Stands in for an SB3 model: returns the last three observation dims as the action."""

    def __init__(self, dim: int):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (3,), np.float32)

    def predict(self, obs, deterministic=True):
        return np.asarray(obs)[..., -3:], None


def test_integral_features_state_reset_and_predict():
    """HistoryFeatures(integral_tau): z ← λz + (1−λ)e of the observed angle error; LearnedAgent.predict carries
    the same memory in ``state`` (identical to the gym wrapper), and ``episode_start`` resets it."""
    from agents.policy import LearnedAgent
    from agents.wrappers import HistoryFeatures, history_features, integral_lambda
    from quad_attitude_env.task import OBS_SLICES

    tau = 0.5
    env = HistoryFeatures.wrap(gym.make("QuadAttitude-v0", episode_seconds=1), integral_tau=tau)
    alpha = env.transforms[0].alpha
    lam = integral_lambda(env.unwrapped.dt, tau)
    assert lam == pytest.approx(np.exp(-0.01 / tau))
    assert env.observation_space.shape == (19 + 9,)
    agent = LearnedAgent(_EchoModel(28), history_alpha=alpha, integral_lambda=lam)
    assert agent.stateful
    feat, _ = env.reset(seed=4)
    err = OBS_SLICES["angle_error"]
    z = (1 - lam) * feat[err].astype(np.float64)
    state, start, raw = None, np.array([True]), []
    for k in range(30):
        assert env.observation_space.contains(feat)
        np.testing.assert_allclose(feat[-3:], z, rtol=1e-5, atol=1e-9)
        a, state = agent.predict(feat[:19], state=state, episode_start=start, deterministic=True)
        np.testing.assert_array_equal(a, np.clip(feat[-3:], -1, 1))  # the agent saw the wrapper's features
        start = np.array([False])
        raw.append(feat[:19])
        feat, *_ = env.step(np.full(3, 0.02 * (-1) ** k, np.float32))
        z = lam * z + (1 - lam) * feat[err].astype(np.float64)
    assert np.abs(z).max() > 0
    # episode_start resets the memory mid-stream (also for a batch row), as a fresh wrapper would
    _, s_fresh = history_features(np.stack(raw[5:6]), None, None, alpha, lam)
    _, s_reset = history_features(np.stack(raw[5:6]), state, np.array([True]), alpha, lam)
    np.testing.assert_array_equal(s_reset, s_fresh)
    np.testing.assert_allclose(s_reset[0, 6:], (1 - lam) * raw[5][err].astype(np.float64))
    batch = np.stack([raw[6], raw[6]])
    _, s2 = history_features(batch, np.concatenate([state, state]), np.array([False, True]), alpha, lam)
    np.testing.assert_allclose(s2[0, 6:], lam * state[0, 6:] + (1 - lam) * raw[6][err])
    np.testing.assert_allclose(s2[1, 6:], (1 - lam) * raw[6][err].astype(np.float64))
    # an old 6-wide state (no integral) is treated as no memory; integral_tau must be positive
    _, s3 = history_features(batch, np.zeros((2, 6)), None, alpha, lam)
    assert s3.shape == (2, 9)
    with pytest.raises(ValueError):
        integral_lambda(0.01, 0.0)
    # fine-resolution features: tanh(e/s), tanh((ref_rates - rates)/(10 s)), tanh(z/s)
    s = 0.01
    f4, s4 = history_features(batch, np.concatenate([state, state]), None, alpha, lam, fine_scale=s)
    assert f4.shape == (2, 19 + 9 + 9)
    np.testing.assert_allclose(f4[:, 28:31], np.tanh(batch[:, err] / s), rtol=1e-5)
    rate_err = batch[:, OBS_SLICES["ref_rates"]] - batch[:, OBS_SLICES["rates"]]
    np.testing.assert_allclose(f4[:, 31:34], np.tanh(rate_err / (10 * s)), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(f4[:, 34:37], np.tanh(s4[:, 6:9] / s), rtol=1e-5, atol=1e-6)


def test_ship_of_a_run_without_a_learning_curve_leaves_no_stale_curve(tiny_run: Path, tmp_path: Path):
    from quad_attitude_env.evaluation.shipping import ship

    (tmp_path / "tiny_learning_curve.png").write_bytes(b"an earlier agent's")
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / "learning_curve.csv").write_text("timesteps,wall_s,rmse_mean_deg,return,terminations\n")  # --eval-freq 0
    ship(run, "tiny", episodes=2, dest=tmp_path, baselines=("pid",))
    assert (tmp_path / "tiny.zip").exists() and (tmp_path / "tiny.json").exists()
    assert not (tmp_path / "tiny_learning_curve.png").exists() and not (tmp_path / "tiny_learning_curve.csv").exists()


def test_the_training_progress_bar_ends_at_its_total(monkeypatch):
    """SB3 runs whole rollouts (n_steps x n_envs), so learn(100) of a PPO with 32 x 2 runs 128 steps: the bar's
    total is the 128 that run, its label says 100 were asked, and its count stops at the total."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.training import progress_bar, steps_to_run
    from quad_attitude_env.env import QuadAttitudeEnv

    assert steps_to_run(1_500_000, 16, 2048) == 1_507_328  # the 1,507,328/1,500,000 the old bar ended at
    assert steps_to_run(1_507_328, 16, 2048) == 1_507_328 and steps_to_run(5, 2) == 6
    monkeypatch.delenv("TQDM_DISABLE", raising=False)
    venv = make_vec_env(lambda: QuadAttitudeEnv("default", episode_seconds=0.5), n_envs=2)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    bar = progress_bar()
    model.learn(100, callback=bar)
    assert model.num_timesteps == 128
    assert bar.total == 128 and bar.count == 128 and bar.pbar.total == 128
    assert "100 asked" in bar.pbar.desc and "64-step rollouts" in bar.pbar.desc
