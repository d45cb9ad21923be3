"""Actuation and sensing latency: exact semantics against delays applied outside the env and the public physics."""

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401
from quad_attitude_env import dynamics as dyn
from quad_attitude_env import jit, noise
from quad_attitude_env.task import OBS_SLICES
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

PHYSICAL = ("euler", "rates", "quaternion", "rotor_rpm", "torque", "disturbance_torque")
MEASURED = np.r_[OBS_SLICES["angles"], OBS_SLICES["rates"]]


def make(actuation_s=0.0, sensing_s=0.0, backend=None, **kw):
    env = gym.make("QuadAttitude-v0", disturbances={"latency": {"actuation_s": actuation_s, "sensing_s": sensing_s}},
                   **kw)  # fmt: skip
    if backend:
        env.unwrapped.task.backend = backend
    return env


def actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-0.4, 0.4, (n, 3))


@pytest.mark.parametrize("backend", jit.BACKENDS)
def test_10ms_actuation_latency_equals_delaying_the_actions_by_one_step(backend):
    delayed, plain = make(actuation_s=0.01, backend=backend), make(backend=backend)
    delayed.reset(seed=7)
    plain.reset(seed=7)
    acts = actions(120)
    hover = plain.unwrapped.scenario.params.hover_rpm
    for k in range(120):
        _, _, te1, _, i1 = delayed.step(acts[k])
        _, _, te2, _, i2 = plain.step(acts[k - 1] if k else np.zeros(3))
        if k == 0:  # before the first command arrives the rotors hold the reset command: hover, zero torque
            np.testing.assert_allclose(i1["rotor_rpm_cmd"], hover, rtol=1e-12)
            np.testing.assert_allclose(i1["torque"], 0.0, atol=1e-12)
        for key in (*PHYSICAL, "rotor_rpm_cmd"):
            np.testing.assert_array_equal(i1[key], i2[key], err_msg=f"{key} at step {k}")
        assert te1 == te2


@pytest.mark.parametrize("backend", jit.BACKENDS)
def test_10ms_sensing_latency_shows_the_zero_latency_measurement_of_one_step_earlier(backend):
    delayed, plain = make(sensing_s=0.01, backend=backend), make(backend=backend)
    o1, _ = delayed.reset(seed=3)
    o2, _ = plain.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)  # before any delayed measurement exists: the initial measurement
    previous = o2
    for k, a in enumerate(actions(100, seed=1)):
        o1, _, _, _, i1 = delayed.step(a)
        o2, _, _, _, i2 = plain.step(a)
        np.testing.assert_array_equal(o1[MEASURED], previous[MEASURED], err_msg=f"step {k}")
        np.testing.assert_array_equal(i1["euler"], i2["euler"])  # the plant itself is unchanged
        ref = o1[OBS_SLICES["ref_angles"]]  # the error is formed with the current reference
        np.testing.assert_allclose(o1[OBS_SLICES["angle_error"]], dyn.wrap_angle(ref - o1[OBS_SLICES["angles"]]),
                                   atol=1e-6)  # fmt: skip
        previous = o2


def test_substep_actuation_latency_against_the_public_rk4():
    """2.5 ms = one substep: the first substep of step k integrates step k−1's command, the other three step k's."""
    env = make(actuation_s=0.0025)
    env.reset(seed=2)
    u = env.unwrapped
    s, p = u.scenario, u.scenario.params
    plant = u._episode.plant
    prev_cmd = np.full((1, 4), p.hover_rpm)
    for a in actions(40, seed=4):
        x0 = u._x.copy()
        _, _, _, _, info = env.step(a)
        cmd = dyn.mix(a[None] * u.torque_scale, p.hover_thrust, p.allocation_inverse, p.rpm_min, p.rpm_max)
        tau = info["disturbance_torque"][None]
        x1 = dyn.rk4_step(x0, prev_cmd, tau, plant, s.physics_dt, 1)
        x1 = dyn.rk4_step(x1, cmd, tau, plant, s.physics_dt, s.substeps - 1)
        np.testing.assert_allclose(u._x, x1, rtol=1e-12, atol=1e-12)
        prev_cmd = cmd


def test_substep_sensing_latency_measures_one_substep_before_the_step_ends():
    env = make(sensing_s=0.0025)
    env.reset(seed=5)
    u = env.unwrapped
    s = u.scenario
    sns = s.disturbances.sensor_noise
    std = np.array([sns.angle_std] * 3 + [sns.rate_std] * 3)
    ep = u._episode
    for k, a in enumerate(actions(30, seed=6)):
        x0 = u._x.copy()
        obs, _, _, _, info = env.step(a)
        cmd = dyn.mix(a[None] * u.torque_scale, s.params.hover_thrust, s.params.allocation_inverse,
                      s.params.rpm_min, s.params.rpm_max)  # fmt: skip
        x_m = dyn.rk4_step(x0, cmd, info["disturbance_torque"][None], ep.plant, s.physics_dt, s.substeps - 1)
        m = (k + 1) * s.substeps - 1  # the substep the observation at k + 1 shows
        w = noise.normals(ep.key, [m])[0, 0, 0:6]
        truth = np.concatenate((dyn.quat_to_euler(x_m[:, dyn.QUAT])[0], x_m[0, dyn.RATES]))
        expected = truth + ep.sensor_bias[0] + std * w
        expected[:3] = dyn.wrap_angle(expected[:3])
        np.testing.assert_allclose(obs[MEASURED], expected, atol=2e-6)


def test_latency_changes_no_other_exogenous_input():
    configs = [False, {"actuation_s": 0.0075, "sensing_s": 0.02}, {"actuation_s": (0.0, 0.03), "sensing_s": 0.004}]
    seqs, episodes = [], []
    for cfg in configs:
        env = gym.make("QuadAttitude-v0", disturbances={"latency": cfg})
        env.reset(seed=11)
        episodes.append(env.unwrapped._episode)
        seqs.append(np.array([env.step(a)[4]["disturbance_torque"] for a in actions(80, seed=cfg is False)]))
    for ep, seq in zip(episodes[1:], seqs[1:]):
        np.testing.assert_array_equal(seq, seqs[0])
        for name in ("key", "sinusoid", "sensor_bias"):
            np.testing.assert_array_equal(getattr(ep, name), getattr(episodes[0], name))
        for a, b in zip(ep.reference, episodes[0].reference):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ep.plant.inertia, episodes[0].plant.inertia)
    assert not np.array_equal(episodes[1].latency, episodes[2].latency)


def test_presets_and_keyword():
    for name, (lo, hi) in {"default": (0.003, 0.011), "hard": (0.006, 0.025)}.items():
        venv = QuadAttitudeVectorEnv(256, scenario=name)
        venv.reset(seed=0)
        total = venv.task.episode(venv._arrays, np.arange(256)).latency.sum(axis=1)
        h = venv.scenario.physics_dt
        assert lo - h <= total.min() and total.max() <= hi + h and total.std() > 0, (name, total.min(), total.max())
    for name in ("seed", "seed_ideal"):
        env = gym.make("QuadAttitude-v0", scenario=name)
        env.reset(seed=0)
        np.testing.assert_array_equal(env.unwrapped._episode.latency, 0.0)
    env = gym.make("QuadAttitude-v0", disturbances={"latency": {"actuation_s": 0.01}})
    env.reset(seed=0)
    assert env.unwrapped._episode.latency[0, 0] == pytest.approx(0.01)


def test_ring_buffers_are_sized_by_the_scenario_maximum():
    small = QuadAttitudeVectorEnv(2, disturbances={"latency": False})
    big = QuadAttitudeVectorEnv(2, disturbances={"latency": {"actuation_s": 0.05, "sensing_s": 0.05}})
    assert small.task.command_slots == 2 and small.task.measurement_slots == 1
    assert big.task.command_slots == 5 + 2 and big.task.measurement_slots == 5 + 1
    assert big._arrays.z.shape[1] == 3 + 4 * 7 + 6 * 6


@pytest.mark.parametrize(
    "value",
    [-0.001, (0.01, 0.005), (0.0, np.inf), (0.1, 0.2, 0.3), "fast"],
)
def test_invalid_latency_raises_naming_the_field(value):
    with pytest.raises(ValueError, match="latency.actuation_s"):
        gym.make("QuadAttitude-v0", disturbances={"latency": {"actuation_s": value}})
