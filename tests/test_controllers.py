"""Tests of the classical controllers (controllers/): interface, the paper's formulas, params, closed loop."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from controllers import CascadePID, PIDParams, PPNPICascade, PPNPIParams, gamma, rho
from quad_attitude_env import OBS_DIM, OBS_SLICES

REPO = Path(__file__).resolve().parents[1]
MAKERS = {
    "ppn_pi": lambda env: PPNPICascade.from_env(env),
    "ppn_pi_tuned": lambda env: PPNPICascade.from_env(env, "tuned"),
    "pid": lambda env: CascadePID.from_env(env),
    "ppn_pi_margins": lambda env: PPNPICascade.from_env(env, "margins"),
    "pid_margins": lambda env: CascadePID.from_env(env, "margins"),
}


def make_env(scenario="default", **kw):
    return gym.make("QuadAttitude-v0", scenario=scenario, **kw)


def run_episode(env, ctrl, seed=0, options=None):
    """Single-env loop; returns true angle errors (T, 3) [rad], Υ history (T, 6) or None, terminated."""
    obs, _ = env.reset(seed=seed, options=options)
    state, errs, ups = None, [], []
    while True:
        action, state = ctrl.predict(obs, state)
        if isinstance(ctrl, PPNPICascade):
            ups.append(np.concatenate(ctrl.normalized_errors(state), axis=1)[0])
        obs, _, terminated, truncated, info = env.step(action)
        errs.append(info["angle_error"])
        if terminated or truncated:
            return np.array(errs), (np.array(ups) if ups else None), terminated


# ---- interface --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(MAKERS))
def test_shapes_dtype_and_action_space(name):
    env = make_env()
    ctrl = MAKERS[name](env)
    obs, _ = env.reset(seed=1)
    action, state = ctrl.predict(obs)
    assert action.shape == (3,) and action.dtype == np.float32
    assert env.action_space.contains(action)
    assert state.shape == (1, ctrl.state_dim)
    batch = np.stack([obs, obs * 0.5, obs * 0]).astype(np.float32)
    batch[:, OBS_SLICES["angle_error"]] = [[3.0, -3.0, 3.0], [0.01, 0.0, -0.01], [0.0, 0.0, 0.0]]  # saturate row 0
    actions, state = ctrl.predict(batch, None, np.ones(3, dtype=bool), deterministic=True)
    assert actions.shape == (3, 3) and actions.dtype == np.float32
    assert all(env.action_space.contains(a) for a in actions)
    assert state.shape == (3, ctrl.state_dim)
    with pytest.raises(ValueError, match="observation must have shape"):
        ctrl.predict(np.zeros(OBS_DIM + 1))


@pytest.mark.parametrize("name", ["ppn_pi_tuned", "pid"])
def test_state_reset_and_batch_independence(name):
    env = make_env(episode_seconds=0.3)
    ctrl = MAKERS[name](env)
    # two different episodes, run alone and side by side in one batch
    trajs = []
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        state, rows = None, []
        for _ in range(20):
            rows.append(obs)
            action, state = ctrl.predict(obs, state)
            obs, *_ = env.step(action)
        trajs.append(np.array(rows))
    solo = [[], []]
    for i in range(2):
        state = None
        for obs in trajs[i]:
            a, state = ctrl.predict(obs, state)
            solo[i].append(a)
    state, batch = None, []
    for t in range(20):
        a, state = ctrl.predict(np.stack([trajs[0][t], trajs[1][t]]), state, np.array([t == 0, t == 0]))
        batch.append(a)
    batch = np.array(batch)
    np.testing.assert_array_equal(batch[:, 0], np.array(solo[0]))
    np.testing.assert_array_equal(batch[:, 1], np.array(solo[1]))
    # memory builds up, episode_start wipes exactly the flagged row, and resetting twice is the same
    assert np.any(state != 0)
    obs2 = np.stack([trajs[0][5], trajs[1][5]])
    a_fresh, _ = ctrl.predict(obs2, None)
    a_mixed, s_mixed = ctrl.predict(obs2, state, np.array([True, False]))
    a_cont, _ = ctrl.predict(obs2, state, np.array([False, False]))
    np.testing.assert_array_equal(a_mixed[0], a_fresh[0])
    np.testing.assert_array_equal(a_mixed[1], a_cont[1])
    np.testing.assert_array_equal(
        ctrl.reset(ctrl.reset(state, [True, False]), [True, False]), ctrl.reset(state, [1, 0])
    )
    # the input state is never modified in place
    before = state.copy()
    ctrl.predict(obs2, state, np.array([True, True]))
    np.testing.assert_array_equal(state, before)


@pytest.mark.parametrize("name", ["ppn_pi", "pid"])
def test_evaluate_policy_runs_on_dummy_vec_env(name):
    venv = DummyVecEnv([lambda: Monitor(make_env(episode_seconds=1.0))] * 4)  # Monitor: SB3's episode bookkeeping
    env0 = venv.envs[0]
    ctrl = MAKERS[name](env0)
    rewards, lengths = evaluate_policy(ctrl, venv, n_eval_episodes=4, return_episode_rewards=True)
    assert len(rewards) == 4 and all(np.isfinite(rewards))
    if name == "pid":
        assert lengths == [100] * 4  # survives the 1 s episodes


# ---- the paper's formulas -------------------------------------------------------------------------------------------
def test_rho_and_gamma_hand_values():
    # ρ(t) = (ρ0 − ρ∞)e^(−lt) + ρ∞
    assert rho(0.0, 0.1, 0.03, 1.0) == pytest.approx(0.1)
    assert rho(1.0, 0.1, 0.03, 1.0) == pytest.approx(0.07 * np.exp(-1.0) + 0.03)  # 0.0557516...
    assert rho(1.0, 0.1, 0.03, 1.0) == pytest.approx(0.0557516, abs=1e-7)
    assert rho(0.5, 1.0, 0.03, 4.0) == pytest.approx(0.97 * np.exp(-2.0) + 0.03)  # 0.161276...
    assert rho(1e3, 1.0, 0.03, 4.0) == pytest.approx(0.03)
    # Γ(Υ) = Υ + Υ³/3 + Υ⁵/5
    assert gamma(0.0) == 0.0
    assert gamma(1.0) == pytest.approx(1 + 1 / 3 + 1 / 5)  # 1.5333...
    assert gamma(0.5) == pytest.approx(0.5 + 0.125 / 3 + 0.03125 / 5)  # 0.547917
    assert gamma(-2.0) == pytest.approx(-(2 + 8 / 3 + 32 / 5))  # −11.0667
    np.testing.assert_allclose(gamma(np.array([0.1, -0.1])), [0.1003353, -0.1003353], atol=1e-6)  # ≈ artanh


def test_upsilon_clip_bounds_gamma():
    dt, scale, inertia = 0.01, np.ones(3), np.ones(3)
    obs = np.zeros(OBS_DIM)
    obs[OBS_SLICES["angle_error"]] = [0.5, -0.5, 0.0]  # Υ1 = ±5 at t = 0
    params = PPNPIParams(lambda_p=1.0, lambda_i=0.0, k_p=1.0, k_i=0.0, upsilon_max=1.25)
    _, state = PPNPICascade(params, dt=dt, torque_scale=scale, inertia=inertia).predict(obs)
    np.testing.assert_allclose(state[0, :3], np.array([1, -1, 0]) * gamma(1.25) * dt)  # ∫Γ1 of the clipped Υ
    np.testing.assert_allclose(
        PPNPICascade(params, dt=dt, torque_scale=scale, inertia=inertia).normalized_errors(state)[0][0], [5, -5, 0]
    )


def test_ppn_pi_first_step_matches_hand_computation():
    """One step of the paper's law at t = 0 (integrators 0): α1 = Λ_P Γ(z1/ρ1(0)), U = K_P Γ((α1 − ω)/ρ2(0))."""
    dt, scale, inertia = 0.01, np.array([1.5, 1.5, 1.2]), np.array([6.23e-3, 6.23e-3, 1.12e-3])
    obs = np.zeros(OBS_DIM)
    obs[OBS_SLICES["angle_error"]] = [0.05, -0.02, 0.01]
    obs[OBS_SLICES["rates"]] = [0.1, 0.0, -0.2]
    p = PPNPIParams.paper()
    alpha = np.array(p.lambda_p) * gamma(obs[12:15] / 0.1)
    u = np.array(p.k_p) * gamma((alpha - obs[3:6]) / 1.0)
    for units, expected in (("accel", u * inertia / scale), ("torque", u / scale)):
        ctrl = PPNPICascade(p.replace(units=units), dt=dt, torque_scale=scale, inertia=inertia)
        action, state = ctrl.predict(obs)
        np.testing.assert_allclose(action, np.clip(expected, -1, 1), rtol=1e-6)
        y1, y2 = ctrl.normalized_errors(state)
        np.testing.assert_allclose(y1[0], obs[12:15] / 0.1)
        np.testing.assert_allclose(y2[0], alpha - obs[3:6])
        np.testing.assert_allclose(state[0, :3], gamma(obs[12:15] / 0.1) * dt)  # ∫Γ1 after one step


def test_pid_desired_rates_is_its_rate_setpoint():
    """desired_rates = clip(K_att·z1 + feedforward, ±rate_max); with I = D = 0 and rate_p = 1 the action is
    exactly (setpoint − ω)·J/torque_scale, which ties it to what the inner loop tracks."""
    dt, scale, inertia = 0.01, np.array([1.5, 1.5, 1.2]), np.array([6.23e-3, 6.23e-3, 1.12e-3])
    obs = np.zeros((2, OBS_DIM))
    obs[:, OBS_SLICES["angle_error"]] = [[0.05, -0.02, 0.01], [1.0, 0.0, -1.0]]
    obs[:, OBS_SLICES["rates"]] = [[0.1, 0.0, -0.2], [0.0, 0.3, 0.0]]
    params = PIDParams(att_p=(6.0, 5.0, 3.0), rate_max=(3.0, 3.0, 2.0), rate_p=1.0, rate_i=0.0, rate_d=0.0)
    for ff in (False, True):
        obs[:, OBS_SLICES["ref_rates"]] = [[0.2, -0.1, 0.3], [0.0, 0.0, 0.1]] if ff else 0.0
        ctrl = CascadePID(params.replace(feedforward=ff), dt=dt, torque_scale=scale, inertia=inertia)
        sp = ctrl.desired_rates(obs)
        body_ff = np.zeros((2, 3))
        if ff:
            from quad_attitude_env.dynamics import euler_rates_to_body_rates

            body_ff = euler_rates_to_body_rates(obs[:, OBS_SLICES["angles"]], obs[:, OBS_SLICES["ref_rates"]])
        expected = np.clip(np.array([6.0, 5.0, 3.0]) * obs[:, OBS_SLICES["angle_error"]] + body_ff, -3.0, 3.0)
        expected[:, 2] = np.clip(expected[:, 2], -2.0, 2.0)
        np.testing.assert_allclose(sp, expected, rtol=1e-12)
        action, _ = ctrl.predict(obs)
        np.testing.assert_allclose(action, np.clip((sp - obs[:, 3:6]) * inertia / scale, -1, 1), rtol=1e-5)


# ---- parameters -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (PPNPIParams, {"rho1_0": 0.02}, "rho1_0"),
        (PPNPIParams, {"rho2_inf": (0.03, 0.0, 0.03), "rho2_0": 1.0}, "rho2_inf"),
        (PPNPIParams, {"l1": -1.0}, "l1"),
        (PPNPIParams, {"k_p": (1.0, -1.0, 1.0)}, "k_p"),
        (PPNPIParams, {"lambda_i": (1.0, 2.0)}, "lambda_i"),
        (PPNPIParams, {"units": "newton"}, "units"),
        (PPNPIParams, {"upsilon_max": 0.0}, "upsilon_max"),
        (PIDParams, {"rate_d": -0.1}, "rate_d"),
        (PIDParams, {"rate_max": 0.0}, "rate_max"),
        (PIDParams, {"att_p": [1.0, 2.0, 3.0, 4.0]}, "att_p"),
        (PIDParams, {"d_cutoff_hz": 0.0}, "d_cutoff_hz"),
    ],
)
def test_param_validation_names_the_field(cls, kwargs, field):
    with pytest.raises(ValueError, match=field):
        cls(**kwargs)


@pytest.mark.parametrize("params", [PPNPIParams.paper(), PPNPIParams.tuned(), PIDParams(), PIDParams.tuned()])
def test_params_round_trip_and_unknown_keys(params):
    data = params.to_dict()
    assert json.loads(json.dumps(data)) == data
    assert type(params).from_dict(data) == params
    with pytest.raises(ValueError, match="kp_typo"):
        type(params).from_dict({**data, "kp_typo": 1.0})
    with pytest.raises(ValueError, match="kp_typo"):
        params.replace(kp_typo=1.0)
    assert PPNPIParams(k_p=2.0).k_p == (2.0, 2.0, 2.0)  # scalars broadcast to the 3 axes


def test_from_env_defaults_and_presets():
    env = make_env()
    assert PPNPICascade.from_env(env).params == PPNPIParams.paper()
    assert PPNPICascade.from_env(env, "tuned").params == PPNPIParams.tuned()
    assert PPNPICascade.from_env(env, units="torque").params.units == "torque"
    assert CascadePID.from_env(env).params == PIDParams.tuned()
    assert CascadePID.from_env(env, "hand").params == PIDParams()
    ctrl = CascadePID.from_env(env)
    assert ctrl.dt == env.unwrapped.dt
    np.testing.assert_array_equal(ctrl.torque_scale, env.unwrapped.torque_scale)
    with pytest.raises(ValueError, match="preset"):
        PPNPICascade.from_env(env, "nope")


# ---- closed loop ----------------------------------------------------------------------------------------------------
# The PID sets and the margin-tuned PPN-PI; the shipped PPN-PI (simulation criterion) stays upright but its weak
# yaw loop does not track within 5° in the last second (docs/findings.md), so it is not held to it.
@pytest.mark.parametrize("name", ["ppn_pi_margins", "pid", "pid_margins"])
def test_keeps_upright_from_10_degree_tilt(name):
    env = make_env(episode_seconds=3.0)
    ctrl = MAKERS[name](env)
    errs, _, terminated = run_episode(env, ctrl, seed=5, options={"initial_angles": np.deg2rad([10.0, -10.0, 0.0])})
    assert not terminated
    assert np.rad2deg(np.abs(errs[-100:])).max() < 5.0  # tracking again in the last second


# ---- the envelope on the paper's scenario ---------------------------------------------------------------------------
def test_ppn_pi_paper_gains_idealized_rotor_keeps_angle_envelope():
    """Paper gains, accel units, idealized rotor (motor_tau 3 ms) at 500 Hz on ``seed`` (10 s). Measured:
    RMSE (0.094, 0.094, 0.697)°, max |Υ1| (0.13, 0.13, 0.46) → 0 % angle-envelope violations; |Υ2| ≥ 1 on
    2.96 % of steps (any axis; max |Υ2| 1.34) — the truncated Γ has no barrier, so the rate envelope leaks."""
    env = make_env("seed", control_hz=500, params={"motor_tau": 0.003})
    errs, ups, terminated = run_episode(env, PPNPICascade.from_env(env))
    assert not terminated
    assert np.abs(ups[:, :3]).max() < 1.0  # angle envelope never violated
    rate_violation = np.mean(np.any(np.abs(ups[:, 3:]) >= 1.0, axis=1))
    assert 0.0 < rate_violation < 0.035
    np.testing.assert_array_less(np.rad2deg(np.sqrt(np.mean(errs**2, axis=0))), [0.12, 0.12, 0.8])


def test_ppn_pi_paper_gains_diverge_on_realistic_plant():
    """Paper gains at the default 100 Hz with the 30 ms rotor lag: the episode ends after 70 steps (accel units)
    and 40 steps (torque units; a spin beyond 50 rad/s, 11 steps before its tilt beyond 60°); measured on ``seed``
    (seed 0, counter-based noise streams)."""
    env = make_env("seed", episode_seconds=2.0)
    for units, steps in (("accel", 70), ("torque", 40)):
        errs, _, terminated = run_episode(env, PPNPICascade.from_env(env, units=units))
        assert terminated and abs(len(errs) - steps) <= 10


def test_ppn_pi_nominal_envelope_on_seed():
    """Nominal-only tuned PPN-PI on ``seed`` at 100 Hz, measured: RMSE (0.154, 0.210, 0.348)°, max |Υ1|
    (0.13, 0.10, 0.19) → 0 % angle-envelope violations (its own envelope, ρ1∞ ≈ 0.06–0.08 rad, and the
    paper's, ρ1∞ = 0.03 rad); but |Υ2| ≥ 1 on 92.3 % of steps: the tuner shrank ρ2∞ to ≈ 0.016 rad/s and clips
    Υ at 1.25, so the inner loop runs as a near-relay outside its envelope — the rate envelope is not kept."""
    env = make_env("seed")
    errs, ups, terminated = run_episode(env, PPNPICascade.from_env(env, "nominal"))
    assert not terminated
    assert np.abs(ups[:, :3]).max() < 1.0
    paper = PPNPIParams.paper()
    t = np.arange(len(errs))[:, None] * env.unwrapped.dt  # true error after step k vs the paper's ρ1 at t_k+1
    assert np.all(np.abs(errs) < rho(t + env.unwrapped.dt, paper.rho1_0, paper.rho1_inf, paper.l1))
    rate_violation = np.mean(np.any(np.abs(ups[:, 3:]) >= 1.0, axis=1))
    assert 0.85 < rate_violation < 0.97
    np.testing.assert_array_less(np.rad2deg(np.sqrt(np.mean(errs**2, axis=0))), [0.2, 0.25, 0.4])


# ---- the one-env fast path (floats) equals the batched path (arrays) ------------------------------------------
FAST_PATH_MAKERS = {
    **MAKERS,
    "ppn_pi_torque_all_options": lambda env: PPNPICascade.from_env(
        env, units="torque", anti_windup=True, feedforward=True, upsilon_max=1.3
    ),
    "pid_hand_no_feedforward": lambda env: CascadePID.from_env(env, "hand", feedforward=False),
}


@pytest.mark.parametrize("name", sorted(FAST_PATH_MAKERS))
def test_one_env_fast_path_equals_batched_path(name):
    """``predict`` on one observation runs the law per axis on Python floats; the batch runs it on arrays.
    Same law, same rounding: bit-identical on random observations and states (saturating and not, fresh and
    continued rows, every input form of one env)."""
    env = make_env()
    ctrl = FAST_PATH_MAKERS[name](env)
    rng = np.random.default_rng(7)
    n = 300
    obs = (rng.normal(0.0, 1.0, (n, OBS_DIM)) * rng.choice([0.01, 0.3, 3.0], (n, OBS_DIM))).astype(np.float32)
    obs[:, OBS_SLICES["time"]] = rng.choice([0.0, 0.01, 0.5, 3.0, 9.99], (n, 1))
    state = rng.normal(0.0, 1.0, (n, ctrl.state_dim)) * rng.choice([0.0, 0.1, 10.0, 1e3], (n, ctrl.state_dim))
    if isinstance(ctrl, CascadePID):
        state[:, 6] = rng.choice([0.0, 1.0], n)  # the PID's started flag
    start = rng.random(n) < 0.1
    batch_a, batch_s = ctrl.predict(obs, state, start)
    # the saturated branches are exercised (the criterion's PPN-PI saturates only through its integrators: at
    # its Υ clip it commands 15 % of the roll torque)
    assert np.mean(np.abs(batch_a) == 1.0) > 0.02
    for i in range(n):
        row = slice(i, i + 1)
        for o, s, e in (
            (obs[i], state[row], np.array([start[i]])),
            (obs[row], state[row], bool(start[i])),
            (obs[i].astype(np.float64), state[row].tolist(), [start[i]]),  # a list flag: general path, 1 row
        ):
            a, new = ctrl.predict(o, s, e)
            np.testing.assert_array_equal(np.reshape(a, 3), batch_a[i])
            assert a.shape == np.shape(o)[:-1] + (3,) and a.dtype == np.float32
            np.testing.assert_array_equal(new, batch_s[row])
    # no state: every row fresh, as in the batch
    np.testing.assert_array_equal(ctrl.predict(obs[0])[0], ctrl.predict(obs[:1], None)[0][0])
    np.testing.assert_array_equal(ctrl.predict(obs[0])[1], ctrl.predict(obs[:2], None)[1][:1])


@pytest.mark.parametrize("name", ["ppn_pi_tuned", "pid"])
def test_one_env_fast_path_closed_loop(name):
    """A closed-loop episode through ``predict`` (fast path) and through the array path give the same actions."""
    env = make_env(episode_seconds=1.0)
    ctrl = MAKERS[name](env)
    obs, _ = env.reset(seed=11)
    state = state_rows = None
    for _ in range(100):
        action, state = ctrl.predict(obs, state)
        action_rows, state_rows = ctrl._predict_rows(obs, state_rows, None)
        np.testing.assert_array_equal(action, action_rows)
        np.testing.assert_array_equal(state, state_rows)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break


def test_stack_and_pickle():
    """The tuner's stacked controller gives row i·repeats + m the gains of controller i; controllers pickle
    (for worker processes)."""
    import pickle

    env = make_env()
    a, b = PPNPICascade.from_env(env, "tuned"), PPNPICascade.from_env(env, "tuned", k_p=(1.0, 2.0, 3.0))
    obs = np.stack([env.reset(seed=s)[0] for s in (1, 2)])
    obs[:, OBS_SLICES["time"]] = 0.5
    stacked, _ = PPNPICascade.stack([a, b], repeats=2).predict(np.concatenate([obs, obs]))
    np.testing.assert_array_equal(stacked[:2], a.predict(obs)[0])
    np.testing.assert_array_equal(stacked[2:], b.predict(obs)[0])
    for ctrl in (a, CascadePID.from_env(env)):
        clone = pickle.loads(pickle.dumps(ctrl))
        np.testing.assert_array_equal(clone.predict(obs)[0], ctrl.predict(obs)[0])


@pytest.mark.slow
def test_evaluate_policy_runs_on_subproc_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: make_env(episode_seconds=1.0)] * 2)
    try:
        env = make_env(episode_seconds=1.0)
        for ctrl in (PPNPICascade.from_env(env, "tuned"), CascadePID.from_env(env)):
            rewards, lengths = evaluate_policy(ctrl, venv, n_eval_episodes=2, return_episode_rewards=True)
            assert lengths == [100, 100] and all(np.isfinite(rewards))
    finally:
        venv.close()


def test_registry_names_resolve_to_the_presets():
    from quad_attitude_env.evaluation import make_policy

    env = make_env()
    expected = {
        "pid": (CascadePID, PIDParams.tuned()),
        "pid_nominal": (CascadePID, PIDParams.nominal()),
        "pid_margins": (CascadePID, PIDParams.margins()),
        "ppn_pi": (PPNPICascade, PPNPIParams.paper()),
        "ppn_pi_margins": (PPNPICascade, PPNPIParams.margins()),
        "ppn_pi_tuned": (PPNPICascade, PPNPIParams.tuned()),
        "ppn_pi_nominal": (PPNPICascade, PPNPIParams.nominal()),
    }
    for name, (cls, params) in expected.items():
        policy = make_policy(name, env.unwrapped)
        assert type(policy) is cls and policy.params == params, name
    assert CascadePID.from_env(env).params == PIDParams.tuned() != PIDParams.nominal()
