"""Tests of controllers.margins: margins of loops solved by hand, the plant's small-signal path, and the
predicted delay margin against the closed loop (linear and the env), on the classical laws' analytic loops."""

from __future__ import annotations

import math
from types import SimpleNamespace

import control
import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from controllers import CascadePID, PIDParams, PPNPICascade, stability_margins
from controllers.margins import (
    AXES,
    MARGIN_KEYS,
    analytic_margins,
    loop_margins,
    loop_transfer,
    nominal_latency_s,
    zoh_with_delay,
)
from quad_attitude_env.dynamics import derivative, mix, plant_from_params, rotor_wrench
from quad_attitude_env.params import QuadParams

DT = 0.01


def integrator_loop(gain: float, delay_steps: int) -> control.StateSpace:
    """L(z) = ZOH of gain/s with a delay of ``delay_steps`` control steps: gain·dt/(z − 1)·z^−d."""
    return zoh_with_delay(np.zeros((1, 1)), [gain], np.ones((1, 1)), DT, delay_steps * DT)


@pytest.mark.parametrize("gain, d", [(10.0, 0), (10.0, 2), (30.0, 1), (5.0, 4)])
def test_integrator_loop_margins_match_the_hand_solution(gain, d):
    # |L(e^{jθ})| = gain·dt/(2 sin(θ/2)), ∠L = −π/2 − θ/2 − d·θ  (θ = ω·dt)
    theta_c = 2.0 * math.asin(gain * DT / 2.0)
    pm = math.pi / 2.0 - theta_c / 2.0 - d * theta_c
    theta_180 = math.pi / (1.0 + 2.0 * d)
    gm_db = 20.0 * math.log10(2.0 * math.sin(theta_180 / 2.0) / (gain * DT))
    m = loop_margins(integrator_loop(gain, d))
    assert m["closed_loop_stable"]
    assert m["crossover_rad_s"] == pytest.approx(theta_c / DT, rel=1e-9)
    assert m["phase_margin_deg"] == pytest.approx(math.degrees(pm), abs=1e-7)
    assert m["delay_margin_s"] == pytest.approx(pm / (theta_c / DT), rel=1e-9)
    assert m["gain_margin_db"] == pytest.approx(gm_db, abs=1e-7)


def test_an_unstable_loop_is_flagged():
    m = loop_margins(integrator_loop(250.0, 0))  # pole at 1 − gain·dt = −1.5
    assert not m["closed_loop_stable"] and m["delay_margin_s"] == 0.0 and m["gain_margin_db"] < 0
    assert m["spectral_radius"] == pytest.approx(1.5, rel=1e-12)


@pytest.mark.parametrize("delay", [0.0, 0.0037, 0.01, 0.0234])
def test_zoh_with_fractional_delay_is_exact_for_an_integrator(delay):
    # x⁺ = x + K·(h − τ')·u[k − m] + K·τ'·u[k − m − 1]  =>  L(z) = K·((h − τ')·z + τ') / (z^{m+1}·(z − 1))
    k = 7.0
    m, frac = int(delay // DT + 1e-12), delay - int(delay // DT + 1e-12) * DT
    sys = zoh_with_delay(np.zeros((1, 1)), [k], np.ones((1, 1)), DT, delay)
    for w in (0.3, 5.0, 60.0, 250.0):
        z = np.exp(1j * w * DT)
        expected = k * ((DT - frac) * z + frac) / (z ** (m + 1) * (z - 1.0))
        assert complex(sys(z)) == pytest.approx(expected, rel=1e-10)


def test_torque_command_to_torque_is_the_rotor_lag_around_hover():
    # d(τ)/dt = ∂τ/∂n · (n_cmd − n)/τ_m at n = n_hover must be (τ_cmd − τ)/τ_m to first order in τ_cmd
    p = QuadParams()
    plant = plant_from_params(p)
    x = np.zeros((1, 11))
    x[0, 0] = 1.0
    x[0, 7:11] = p.hover_rpm
    for axis in range(3):
        tau_cmd = np.zeros((1, 3))
        tau_cmd[0, axis] = 1e-3 * p.torque_limits[axis]
        n_cmd = mix(tau_cmd, p.hover_thrust, p.allocation_inverse, p.rpm_min, p.rpm_max)
        dn = derivative(x, n_cmd, np.zeros((1, 3)), plant)[:, 7:11]
        eps = 1e-3  # torque rate by a finite difference of the rotor map along dn
        torque_rate = (rotor_wrench(x[:, 7:11] + eps * dn, plant)[1] - rotor_wrench(x[:, 7:11], plant)[1]) / eps
        expected = tau_cmd[0] / p.motor_tau
        assert torque_rate[0] == pytest.approx(expected, rel=2e-3, abs=2e-3 * expected[axis])


def test_shipped_controllers_give_every_key_on_every_axis():
    env = gym.make("QuadAttitude-v0", scenario="default")
    for ctrl in (CascadePID.from_env(env), PPNPICascade.from_env(env, "tuned")):
        for m in (stability_margins(ctrl, env), analytic_margins(ctrl, env)):
            assert set(m) == set(AXES)
            assert all(set(MARGIN_KEYS) <= set(v) for v in m.values())
            for key in MARGIN_KEYS:  # the symmetric airframe and shared gains
                assert m["roll"][key] == pytest.approx(m["pitch"][key], rel=1e-9)


# A PID whose every axis has a delay margin between 2 and 4 control steps (roll 2.65, yaw 3.45 steps).
ROBUST_PID = PIDParams(rate_p=(37.0, 37.0, 25.0), rate_i=(50.0, 50.0, 20.0), rate_d=(0.7, 0.7, 0.0))


def noiseless_seed_env():
    return gym.make("QuadAttitude-v0", scenario="seed", disturbances={"sinusoid_noise": False})


def test_linear_loop_goes_unstable_at_its_delay_margin():
    env = noiseless_seed_env()
    ctrl = CascadePID.from_env(env, ROBUST_PID)
    for j, axis in enumerate(AXES):
        steps = analytic_margins(ctrl, env)[axis]["delay_margin_s"] / DT
        assert 0.2 < steps % 1.0 < 0.8, "the test needs a margin away from a whole number of steps"
        for extra in (math.floor(steps), math.ceil(steps)):
            closed = control.feedback(loop_transfer(ctrl, env, j, extra_delay_s=extra * DT), 1)
            assert (np.abs(closed.poles()).max() < 1.0) == (extra < steps), (axis, extra, steps)


def _max_error_window(env, ctrl, delay_steps: int) -> tuple[float, float, bool]:
    """Roll |error| max over the first and the last 3 s of the `seed` episode with the actions delayed by
    ``delay_steps`` control steps outside the env (zero torque before the first command arrives)."""
    obs, _ = env.reset(seed=0)
    state, queue, errors = None, [np.zeros(3, dtype=np.float32)] * delay_steps, []
    terminated = truncated = False
    while not (terminated or truncated):
        action, state = ctrl.predict(obs, state)
        queue.append(action)
        obs, _, terminated, truncated, info = env.step(queue.pop(0))
        errors.append(abs(float(info["angle_error"][0])))
    return max(errors[:300]), max(errors[-300:]), terminated


def test_env_goes_unstable_beyond_the_predicted_delay_margin():
    env = noiseless_seed_env()
    ctrl = CascadePID.from_env(env, ROBUST_PID)
    steps = analytic_margins(ctrl, env)["roll"]["delay_margin_s"] / DT
    below, above = math.floor(steps), math.ceil(steps)
    first, last, crashed = _max_error_window(env, ctrl, below)
    assert not crashed and last < 0.01  # rad: tracks to the tens of mrad with no noise
    first_u, last_u, _ = _max_error_window(env, ctrl, above)
    assert last_u > 20.0 * last and last_u > first_u  # diverged from a small error into a large oscillation


def test_nominal_latency_is_the_sum_of_actuation_and_sensing_midpoints():
    latency = SimpleNamespace(enabled=True, actuation_s=(0.002, 0.006), sensing_s=0.001)
    assert nominal_latency_s(SimpleNamespace(disturbances=SimpleNamespace(latency=latency))) == pytest.approx(0.005)
    off = SimpleNamespace(enabled=False, actuation_s=0.01, sensing_s=0.01)
    assert nominal_latency_s(SimpleNamespace(disturbances=SimpleNamespace(latency=off))) == 0.0
    assert nominal_latency_s(SimpleNamespace(disturbances=SimpleNamespace())) == 0.0


def test_latency_in_the_loop_takes_its_own_value_off_the_delay_margin():
    env = noiseless_seed_env()
    ctrl = CascadePID.from_env(env, ROBUST_PID)
    dm = loop_margins(loop_transfer(ctrl, env, 0))["delay_margin_s"]
    for extra in (0.004, 0.0123):  # the crossover moves a little with a fractional delay (ZOH), so not exact
        delayed = loop_margins(loop_transfer(ctrl, env, 0, extra_delay_s=extra))["delay_margin_s"]
        assert delayed == pytest.approx(dm - extra, abs=1.5e-3)
    whole_step = loop_margins(loop_transfer(ctrl, env, 0, extra_delay_s=DT))["delay_margin_s"]
    assert whole_step == pytest.approx(dm - DT, abs=1e-9)  # z^−1 is exact: the same crossover, phase −ω·dt


def test_margins_agree_with_python_control_on_a_delay_free_loop():
    env = gym.make("QuadAttitude-v0", scenario="default", disturbances={"latency": {"enabled": False}})
    ctrl = CascadePID.from_env(env, ROBUST_PID)
    for j, axis in enumerate(AXES):
        loop = loop_transfer(ctrl, env, j)
        ours = analytic_margins(ctrl, env)[axis]
        gm, pm, _, _, wgc, _ = control.stability_margins(control.tf(loop), method="poly")
        assert ours["phase_margin_deg"] == pytest.approx(pm, abs=1e-3)
        assert ours["crossover_rad_s"] == pytest.approx(wgc, rel=1e-5)
        assert ours["gain_margin_db"] == pytest.approx(abs(20 * math.log10(gm)), abs=1e-3)


def test_default_scenario_margins_hold_its_nominal_latency():
    # default draws actuation 1-5 ms and sensing 2-6 ms: nominal 3 + 4 = 7 ms in the loop
    env = gym.make("QuadAttitude-v0", scenario="default")
    no_latency = gym.make("QuadAttitude-v0", scenario="default", disturbances={"latency": {"enabled": False}})
    assert nominal_latency_s(env.unwrapped.scenario) == pytest.approx(0.007, abs=1e-15)
    assert nominal_latency_s(no_latency.unwrapped.scenario) == 0.0
    ctrl = CascadePID.from_env(env, ROBUST_PID)
    for j, axis in enumerate(AXES):
        shifted = loop_margins(loop_transfer(ctrl, no_latency, j, extra_delay_s=0.007))
        assert analytic_margins(ctrl, env)[axis] == shifted


@pytest.mark.parametrize("amplitude", [0.1, 0.5, 1.0, 2.0])
def test_describing_gain_of_the_quintic_matches_the_fourier_coefficients(amplitude):
    from controllers.margins import describing_gain

    # sin³ → (3/4)·sin, sin⁵ → (5/8)·sin: N(A) = 1 + A²/4 + A⁴/8 without a clip
    assert describing_gain(amplitude, math.inf) == pytest.approx(1 + amplitude**2 / 4 + amplitude**4 / 8, rel=1e-9)
    clipped = describing_gain(10.0 * amplitude, amplitude)  # far past the clip: Γ(clip)·4/π / A
    g_clip = amplitude + amplitude**3 / 3 + amplitude**5 / 5
    assert clipped == pytest.approx(4 / math.pi * g_clip / (10.0 * amplitude), rel=0.02)


def test_operating_point_of_a_loop_that_stays_linear_is_its_zero_error_linearization():
    from controllers import PPNPIParams
    from controllers.margins import operating_point
    from quad_attitude_env.scenarios import make_scenario

    scenario = make_scenario("default", episode_seconds=1.0)
    env = gym.make("QuadAttitude-v0", scenario=scenario)
    p = PPNPIParams.margins()  # envelopes and gains both 100x: the same linear loop, |Υ| 100x smaller
    scaled = ("rho1_0", "rho1_inf", "rho2_0", "rho2_inf", "lambda_p", "lambda_i", "k_p", "k_i")
    wide = p.replace(**{f: tuple(100.0 * np.asarray(getattr(p, f))) for f in scaled})
    ctrl = PPNPICascade.from_env(env, wide)
    op = operating_point(ctrl, scenario, [0, 1])
    for loop in ("outer", "inner"):
        assert op["loops"][loop]["linear_fraction"] == [1.0, 1.0, 1.0] and all(op["representative"][loop])
        assert all(abs(g - 1.0) < 1e-2 for g in op["loops"][loop]["gain"])
    zero = analytic_margins(ctrl, scenario)
    for axis in AXES:
        assert op["margins"][axis]["phase_margin_deg"] == pytest.approx(zero[axis]["phase_margin_deg"], abs=1.0)
    assert op["steps"] == 200
