"""The numpy and numba backends run the same kernel source and agree to rounding."""

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401
from quad_attitude_env import dynamics as dyn
from quad_attitude_env import jit
from quad_attitude_env.kernel import REWARD_TERMS
from quad_attitude_env.task import AttitudeTask
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

pytestmark = pytest.mark.skipif(not jit.numba_available(), reason="numba not installed")
KEYS = ("euler", "rates", "quaternion", "reference", "angle_error", "torque", "rotor_rpm", "rotor_rpm_cmd")


def _rollout(backend, scenario, seed=4, steps=250):
    env = gym.make("QuadAttitude-v0", scenario=scenario)
    env.unwrapped.task.backend = backend
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows = [(obs, 0.0, False, False, {})]
    for t in range(steps):
        a = rng.uniform(-0.3, 0.3, 3) if t % 80 < 60 else rng.uniform(-2, 2, 3)
        obs, r, te, tr, info = env.step(a)
        rows.append((obs, r, te, tr, info))
        if te or tr:
            obs, info = env.reset()
            rows.append((obs, 0.0, False, False, info))
    return rows


@pytest.mark.parametrize("scenario", ["default", "seed", "hard"])
def test_single_env_backends_agree(scenario):
    a, b = _rollout("numpy", scenario), _rollout("numba", scenario)
    assert len(a) == len(b)
    assert any(row[2] for row in a) or scenario == "seed"
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(a, b):
        assert (te1, tr1) == (te2, tr2) and list(i1) == list(i2)
        np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-6)
        assert r1 == pytest.approx(r2, rel=1e-9, abs=1e-9)
        for key in KEYS:
            if key in i1:
                np.testing.assert_allclose(i1[key], i2[key], rtol=1e-9, atol=1e-10)


def test_vector_env_backends_agree():
    outs = []
    for backend in jit.BACKENDS:
        venv = QuadAttitudeVectorEnv(16, scenario="hard", backend=backend)
        rng = np.random.default_rng(0)
        obs, _ = venv.reset(seed=0)
        rows = [obs]
        for t in range(120):
            obs, r, te, tr, infos = venv.step(rng.uniform(-1, 1, (16, 3)) * (0.3 if t % 50 < 40 else 2.0))
            rows.append((obs, r, te, tr, infos["rotor_rpm"].copy()))
        outs.append(rows)
    np.testing.assert_allclose(outs[0][0], outs[1][0], atol=1e-6)
    for (o1, r1, te1, tr1, n1), (o2, r2, te2, tr2, n2) in zip(outs[0][1:], outs[1][1:]):
        np.testing.assert_array_equal(te1, te2)
        np.testing.assert_array_equal(tr1, tr2)
        np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(r1, r2, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(n1, n2, rtol=1e-11)


@pytest.mark.parametrize("backend", jit.BACKENDS)
def test_fused_kernel_equals_the_public_dynamics_functions(backend):
    """AttitudeTask.step (the fused kernel) = mix → rk4_step → quat_to_euler of the public batched functions
    (without latency; tests/test_latency.py checks the delayed command against the same functions)."""
    env = gym.make("QuadAttitude-v0", scenario="hard", disturbances={"latency": False})
    env.reset(seed=2)
    u = env.unwrapped
    task = AttitudeTask(u.scenario, backend=backend)
    p, ep = u.scenario.params, u._episode
    rng = np.random.default_rng(3)
    arrays = u._arrays.copy()
    for _ in range(30):
        a = rng.uniform(-1, 1, (1, 3))
        res = task.step(arrays, a)
        n_cmd = dyn.mix(a * task.torque_scale, p.hover_thrust, p.allocation_inverse, p.rpm_min, p.rpm_max)
        tau_d = res.info["disturbance_torque"]
        x_ref = dyn.rk4_step(arrays.x, n_cmd, tau_d, ep.plant, u.scenario.physics_dt, u.scenario.substeps)
        np.testing.assert_allclose(res.state.x, x_ref, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(res.info["rotor_rpm_cmd"], n_cmd, rtol=1e-13)
        np.testing.assert_allclose(res.info["euler"], dyn.quat_to_euler(x_ref[:, dyn.QUAT]), atol=1e-11)
        np.testing.assert_allclose(res.info["torque"], dyn.rotor_wrench(x_ref[:, dyn.ROTORS], ep.plant)[1], atol=1e-12)
        arrays = res.state


@pytest.mark.parametrize("backend", jit.BACKENDS)
def test_nonfinite_state_terminates_with_a_finite_observation(backend):
    env = gym.make("QuadAttitude-v0")
    env.unwrapped.task.backend = backend
    env.reset(seed=0)
    env.unwrapped._x[0, dyn.RATES] = 1e300  # overflows within the step
    obs, r, te, tr, info = env.step(np.zeros(3))
    assert te and not tr and info["termination"] == "nonfinite" and info["nonfinite"]
    crash = env.unwrapped.scenario.reward.crash_penalty
    assert info["reward/crash"] == -crash and info["reward/tracking"] == info["reward/rate"] == 0.0
    assert r == sum(info[f"reward/{term}"] for term in REWARD_TERMS)  # the sum of its terms, as on every step
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(info["euler"])) and np.all(np.isfinite(info["angle_error"]))
    np.testing.assert_array_equal(info["quaternion"], [1.0, 0.0, 0.0, 0.0])


def test_backend_selection(monkeypatch):
    monkeypatch.setenv("QUAD_ATTITUDE_BACKEND", "numpy")
    assert jit.default_backend() == "numpy"
    assert gym.make("QuadAttitude-v0").unwrapped.task.backend == "numpy"
    monkeypatch.setenv("QUAD_ATTITUDE_BACKEND", "fortran")
    with pytest.raises(ValueError, match="QUAD_ATTITUDE_BACKEND"):
        jit.default_backend()
    monkeypatch.delenv("QUAD_ATTITUDE_BACKEND")
    assert jit.default_backend() == "numba"
    with pytest.raises(ValueError, match="backend"):
        QuadAttitudeVectorEnv(2, backend="fortran")


def test_generic_task_step_leaves_its_input_alone():
    env = gym.make("QuadAttitude-v0")
    env.reset(seed=0)
    u = env.unwrapped
    before = u._arrays.copy()
    res = u.task.step(u._arrays, np.full((1, 3), 0.5))
    for name in ("x", "z", "prev", "k", "key", "model"):
        np.testing.assert_array_equal(getattr(u._arrays, name), getattr(before, name))
    assert res.state.k[0] == 1 and not np.array_equal(res.state.x, before.x)
