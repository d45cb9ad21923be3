"""QuadAttitude-v0 as a Gymnasium env: checkers, determinism, spaces, bad input, termination."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.env_checker import data_equivalence
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import quad_attitude_env
from quad_attitude_env import ENV_ID, OBS_SLICES, SCENARIOS

SHORT = {"episode_seconds": 1.0}


def rollout(env, seed, n=300, action_seed=0):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [(obs, info["fingerprint"])]
    for _ in range(n):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, 3).astype(np.float32))
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_gymnasium_and_sb3_checkers_are_clean(scenario):
    env = gym.make(ENV_ID, scenario=scenario)
    with np.errstate(all="raise"):
        with __import__("warnings").catch_warnings():
            __import__("warnings").simplefilter("error")
            gym_check_env(env.unwrapped, skip_render_check=True)
            sb3_check_env(env.unwrapped, warn=True)


def test_make_without_import_by_module_prefix():
    code = "import gymnasium as gym; e = gym.make('quad_attitude_env:QuadAttitude-v0'); print(e.reset(seed=0)[0].shape)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "(19,)"


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_same_seed_gives_identical_rollouts(scenario):
    a = rollout(gym.make(ENV_ID, scenario=scenario), seed=3)
    b = rollout(gym.make(ENV_ID, scenario=scenario), seed=3)
    assert len(a) == len(b)
    assert data_equivalence(a, b, exact=True)


def test_different_seeds_give_different_disturbances():
    env = gym.make(ENV_ID)
    fingerprints, torques = set(), []
    for seed in range(5):
        out = rollout(env, seed=seed, n=20)
        fingerprints.add(out[0][1])
        torques.append(np.array([step[4]["disturbance_torque"] for step in out[1:]]))
    assert len(fingerprints) == 5
    assert all(not np.allclose(torques[0], t) for t in torques[1:])


def test_reset_without_seed_continues_the_stream():
    env = gym.make(ENV_ID)
    _, first = env.reset(seed=0)
    _, second = env.reset()
    _, again = env.reset(seed=0)
    assert first["fingerprint"] != second["fingerprint"]
    assert first["fingerprint"] == again["fingerprint"]


def test_actions_do_not_change_the_exogenous_stream():
    """Two different action sequences see the same disturbance torque and the same next episode."""
    env = gym.make(ENV_ID)
    seqs = []
    for action_seed in (1, 2):
        out = rollout(env, seed=11, n=50, action_seed=action_seed)
        seqs.append(np.array([s[4]["disturbance_torque"] for s in out[1:]]))
        seqs.append(env.reset()[1]["fingerprint"])
    np.testing.assert_array_equal(seqs[0], seqs[2])
    assert seqs[1] == seqs[3]


def test_spaces_and_layout():
    env = gym.make(ENV_ID)
    assert env.observation_space.shape == (19,) and env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert env.action_space.shape == (3,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    covered = np.zeros(19, dtype=int)
    for sl in OBS_SLICES.values():
        covered[sl] += 1
    assert np.all(covered == 1)
    obs, info = env.reset(seed=0)
    assert obs[OBS_SLICES["time"]][0] == 0.0
    np.testing.assert_allclose(info["torque_scale"], env.unwrapped.torque_scale)


def test_seed_scenario_is_the_paper_setup():
    env = gym.make(ENV_ID, scenario="seed")
    obs, _ = env.reset(seed=123)
    np.testing.assert_allclose(np.rad2deg(obs[OBS_SLICES["angles"]]), [1.635, 4.874, 6.359], atol=1e-4)
    np.testing.assert_allclose(obs[OBS_SLICES["rates"]], [0.010, 0.020, 0.015], atol=1e-6)
    ref = np.rad2deg(obs[OBS_SLICES["ref_angles"]])
    np.testing.assert_allclose(
        ref, [5 * np.sin(np.deg2rad(20)), 5 * np.cos(np.deg2rad(10)), 10 * np.sin(np.deg2rad(40))], atol=1e-4
    )
    ref_rate = obs[OBS_SLICES["ref_rates"]]
    expected = np.deg2rad([10 * np.cos(np.deg2rad(20)), -7.5 * np.sin(np.deg2rad(10)), 40 * np.cos(np.deg2rad(40))])
    np.testing.assert_allclose(ref_rate, expected, atol=1e-6)
    # the paper's trajectory does not depend on the seed
    obs2, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs[:12], obs2[:12])


def test_info_and_reward_terms():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([0.1, -0.1, 0.05], dtype=np.float32))
    for key in ("euler", "rates", "quaternion", "reference", "torque", "torque_cmd", "rotor_rpm", "disturbance_torque"):
        assert np.all(np.isfinite(info[key])), key
    terms = [v for k, v in info.items() if k.startswith("reward/")]
    assert len(terms) >= 4
    assert reward == pytest.approx(sum(terms))
    np.testing.assert_allclose(info["torque_cmd"], np.array([0.1, -0.1, 0.05]) * env.unwrapped.torque_scale)


def test_out_of_range_actions_are_clipped():
    a = gym.make(ENV_ID)
    b = gym.make(ENV_ID)
    a.reset(seed=0)
    b.reset(seed=0)
    out_a = a.step(np.array([5.0, -7.0, 1.0]))
    out_b = b.step(np.array([1.0, -1.0, 1.0]))
    assert data_equivalence(out_a, out_b, exact=True)


@pytest.mark.parametrize(
    "action",
    [np.array([np.nan, 0, 0]), np.array([0, np.inf, 0]), np.zeros(2), np.zeros((1, 3)), np.zeros(4), "abc"],
)
def test_bad_actions_raise(action):
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(action)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError):
        quad_attitude_env.QuadAttitudeEnv().step(np.zeros(3))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"scenario": "nope"}, "scenario"),
        ({"control_rate": 100}, "control_rate"),
        ({"control_hz": 0}, "control_hz"),
        ({"control_hz": -5}, "control_hz"),
        ({"substeps": 0}, "substeps"),
        ({"episode_seconds": 0}, "episode_seconds"),
        ({"params": {"inertia": (-1, 1, 1)}}, "Jx"),
        ({"params": {"rpm_min": 9000}}, "rpm_min"),
        ({"params": {"massss": 1}}, "massss"),
        ({"disturbances": {"gusts": True}}, "gusts"),
        ({"disturbances": {"gust": {"std": (-1, 0, 0)}}}, "gust.std"),
        ({"disturbances": {"gust": {"tau": 0}}}, "gust.tau"),
        ({"disturbances": {"sensor_noise": {"rate_sd": 1}}}, "rate_sd"),
        ({"reward": {"angle_scale": 0}}, "angle_scale"),
        ({"max_tilt_deg": 95}, "max_tilt_deg"),
        ({"render_mode": "ascii"}, "render_mode"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode")
def test_invalid_configuration_raises_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make(ENV_ID, **kwargs)


def test_unknown_reset_option_raises():
    with pytest.raises(ValueError, match="initial_anglez"):
        gym.make(ENV_ID).reset(seed=0, options={"initial_anglez": [0, 0, 0]})


def test_overrides_switch_models_off():
    env = gym.make(
        ENV_ID,
        disturbances={
            "sinusoid_noise": False,
            "gust": False,
            "sensor_noise": False,
            "parameter_randomization": False,
            "latency": False,
        },
    )
    out = rollout(env, seed=0, n=20)
    torques = np.array([s[4]["disturbance_torque"] for s in out[1:]])
    assert np.all(torques == 0)
    obs = out[1][0]
    np.testing.assert_allclose(obs[OBS_SLICES["angles"]], out[1][4]["euler"], atol=1e-6)  # no sensor noise


def test_termination_on_tilt_and_truncation_on_time():
    env = gym.make(ENV_ID, **SHORT)
    env.reset(seed=0, options={"initial_angles": [np.deg2rad(58), 0, 0], "initial_rates": [3.0, 0, 0]})
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0, 0], dtype=np.float32))
        if terminated:
            break
    assert terminated and not truncated
    assert info["termination"] == "tilt"
    assert info["reward/crash"] < 0
    calm = gym.make(ENV_ID, disturbances={"sinusoid_noise": False, "gust": False}, **SHORT)
    calm.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = calm.step(np.zeros(3, dtype=np.float32))
        assert not terminated
        steps += 1
    assert steps == 100  # 1 s at 100 Hz
    with pytest.raises(RuntimeError):
        calm.unwrapped.step(np.zeros(3))


def test_control_rate_is_configurable():
    env = gym.make(ENV_ID, control_hz=250, substeps=2, **SHORT)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.dt == pytest.approx(0.004)
    obs, *_ = env.step(np.zeros(3, dtype=np.float32))
    assert obs[OBS_SLICES["time"]][0] == pytest.approx(0.004)


def test_render_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()


def test_observed_reference_matches_the_reference_definition():
    """The kernel's reference (observation) equals references.evaluate_rows on the episode's packed row."""
    from quad_attitude_env.dynamics import wrap_angle
    from quad_attitude_env.references import evaluate_rows

    env = gym.make(ENV_ID).unwrapped
    obs, _ = env.reset(seed=5)
    for k in range(50):
        ref, ref_rate = evaluate_rows(env._episode.reference, k * env.dt)
        np.testing.assert_allclose(obs[OBS_SLICES["ref_angles"]], wrap_angle(ref[0]), atol=1e-6)
        np.testing.assert_allclose(obs[OBS_SLICES["ref_rates"]], ref_rate[0], atol=1e-6)
        obs, *_ = env.step(np.zeros(3, dtype=np.float32))


def test_parameter_mismatch_scales_the_true_plant_only():
    """inertia_scale/thrust_coef_scale move the centre of the plant draw: same seed, the true inertia and c_T are
    scaled exactly, everything else about the episode (and the nominal torque scale) is unchanged."""
    from quad_attitude_env.env import QuadAttitudeEnv

    base = QuadAttitudeEnv("default")
    moved = QuadAttitudeEnv(
        "default", disturbances={"parameter_randomization": {"inertia_scale": 1.3, "thrust_coef_scale": 0.8}}
    )
    base.reset(seed=3)
    moved.reset(seed=3)
    a, b = base._episode, moved._episode
    np.testing.assert_allclose(b.plant.inertia, 1.3 * a.plant.inertia, rtol=1e-15)
    np.testing.assert_allclose(b.plant.thrust_coef, 0.8 * a.plant.thrust_coef, rtol=1e-15)
    np.testing.assert_array_equal(b.plant.drag_coef, a.plant.drag_coef)
    np.testing.assert_array_equal(b.plant.motor_tau, a.plant.motor_tau)
    np.testing.assert_array_equal(b.reference, a.reference)
    np.testing.assert_array_equal(b.sensor_bias, a.sensor_bias)
    np.testing.assert_array_equal(moved.torque_scale, base.torque_scale)
    with pytest.raises(ValueError, match="parameter_randomization.inertia_scale"):
        QuadAttitudeEnv("default", disturbances={"parameter_randomization": {"inertia_scale": 0.0}})
