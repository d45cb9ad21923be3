"""Margins of any policy (controllers.linear, controllers.empirical_margins, agents.linearization): the generic
linear path against the classical laws' analytic loops, the learned Jacobians against finite differences, the
linear loop against the loop measured in the simulator, and the bad-input paths."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from controllers import CascadePID, PPNPICascade, stability_margins
from controllers.empirical_margins import delay_tolerance, frequency_grid, loop_response, response_margins
from controllers.linear import (
    NotLinearizable,
    finite_difference_jacobians,
    hover_point,
    loops,
    policy_jacobians,
    quiet_scenario,
    trajectory_points,
    zero_error_point,
)
from controllers.margins import MARGIN_KEYS, analytic_margins, frequency_response, loop_margins, zoh_with_delay
from quad_attitude_env.scenarios import make_scenario

SCENARIO = make_scenario("default")
CLASSICAL = [(CascadePID, "tuned"), (CascadePID, "margins"), (CascadePID, "nominal"), (PPNPICascade, "paper"),
             (PPNPICascade, "tuned"), (PPNPICascade, "margins"), (PPNPICascade, "nominal")]  # fmt: skip


def _env():
    return gym.make("QuadAttitude-v0", scenario="default")


@pytest.mark.parametrize("cls, preset", CLASSICAL)
def test_the_generic_path_reproduces_the_analytic_margins_of_every_classical_set(cls, preset):
    env = _env()
    ctrl = cls.from_env(env, preset)
    generic, analytic = stability_margins(ctrl, env), analytic_margins(ctrl, env)
    radius = max(m["spectral_radius"] for m in analytic.values())  # the generic loop closes all three axes
    for axis, ref in analytic.items():
        got = generic[axis]
        assert got["closed_loop_stable"] == ref["closed_loop_stable"]
        keys = MARGIN_KEYS if ref["closed_loop_stable"] else ("phase_margin_deg", "crossover_rad_s")
        for key in keys:
            if math.isfinite(ref[key]):
                assert got[key] == pytest.approx(ref[key], rel=1e-3), (axis, key)
            else:
                assert got[key] == ref[key]  # exact: ±inf, a margin with no crossing
        assert got["spectral_radius"] == pytest.approx(radius, rel=1e-3)


def test_at_a_converged_envelope_the_generic_path_agrees_to_1e_4():
    # PPN-PI's envelopes ρ(t) reach ρ∞ only as t → ∞ (the analytic loop's assumption); at t = 60 s they have
    env = _env()
    ctrl = PPNPICascade.from_env(env, "tuned")  # 1° of phase margin: the most sensitive set
    point = zero_error_point(ctrl, 60.0)
    generic = loop_margins(loops(ctrl, env, point)[0])
    ref = analytic_margins(ctrl, env)["roll"]
    for key in MARGIN_KEYS:
        assert generic[key] == pytest.approx(ref[key], rel=1e-4)


def test_a_policys_trim_is_a_rest_point_with_zero_action():
    env = _env()
    for policy in (CascadePID.from_env(env), PPNPICascade.from_env(env, "margins")):
        point = hover_point(policy, SCENARIO)
        assert point.kind == "trim" and point.residual <= 1e-9
        np.testing.assert_allclose(point.observation[15:18], 0.0, atol=1e-12)  # prev_action: no torque
        np.testing.assert_allclose(point.observation[12:15], 0.0, atol=1e-12)  # integral action: zero error


def test_the_quiet_scenario_has_nothing_to_track_or_reject():
    quiet = quiet_scenario(SCENARIO)
    d = quiet.disturbances
    assert not (d.gust.enabled or d.sensor_noise.enabled or d.sinusoid_noise.enabled or d.rotor_failure.enabled)
    assert d.latency.ranges() == ((0.003, 0.003), (0.004, 0.004))
    assert quiet.reference.amplitude_deg == (0.0, 0.0, 0.0)


PRETRAINED = Path(__file__).resolve().parents[1] / "agents" / "pretrained"


def _learned(name: str):
    from agents import load_agent

    try:
        return load_agent(name)
    except (FileNotFoundError, KeyError) as exc:  # pragma: no cover - a checkout without the shipped agents
        pytest.skip(f"{name}: {exc}")


def _relative_gap(a, b) -> float:
    worst = 0.0
    for key in "abcd":
        x, y = getattr(a, key), getattr(b, key)
        if y.size:
            worst = max(worst, float(np.max(np.abs(x - y))) / max(float(np.max(np.abs(y))), 1e-12))
    return worst


@pytest.mark.parametrize("name", ["ppo", "residual", "residual_pid"])
def test_learned_jacobians_match_finite_differences(name):
    policy = _learned(name)
    points = [zero_error_point(policy, 10.0), *trajectory_points(policy, "default", [10000], per_episode=2)]
    for point in points:
        analytic = policy_jacobians(policy, point.observation, point.state)
        numeric = finite_difference_jacobians(policy, point.observation, point.state, obs_step=2e-5, state_step=2e-5)
        assert analytic.state_size == numeric.state_size > 0
        assert _relative_gap(analytic, numeric) < 5e-3, point.kind


def test_a_broken_chain_rule_is_caught():
    # the same check with the observation normalization's slope left out must fail
    policy = _learned("ppo")
    point = zero_error_point(policy, 10.0)
    std = policy.obs_std.copy()
    policy.obs_std = std * 1.5
    wrong = policy_jacobians(policy, point.observation, point.state)
    policy.obs_std = std
    numeric = finite_difference_jacobians(policy, point.observation, point.state, obs_step=2e-5, state_step=2e-5)
    assert _relative_gap(wrong, numeric) > 0.1


def test_the_linear_loop_is_the_loop_the_simulator_closes():
    # a quiet scenario and a small injection: the policy stays in its linear regime, so the loop measured by
    # injection at the actuator is the linear model (a learned agent's prev_action path included)
    quiet = quiet_scenario(SCENARIO)
    policy = _learned(str(PRETRAINED / "ppo_dagger_default.zip"))  # a single-run agent, loadable by path
    w = frequency_grid(quiet, n=8, low=10.0, high=120.0)  # |L| ≫ 1 below: u = d/(1 + L) is lost in rounding
    measured = loop_response(policy, quiet, seeds=[0], frequencies=w, amplitude=0.002)
    model = loops(policy, quiet)
    for j, axis in enumerate(("roll", "pitch")):
        h = np.array([complex(*r) for r in measured[axis]["response"]])
        lin = frequency_response(model[j], w)
        np.testing.assert_allclose(np.abs(h), np.abs(lin), rtol=0.1)
        assert np.max(np.abs(np.angle(h / lin))) < np.deg2rad(8.0)


def test_the_measured_margins_of_the_pid_agree_with_its_linear_margins():
    env = _env()
    pid = CascadePID.from_env(env)
    measured = loop_response(pid, SCENARIO, seeds=range(10000, 10004))
    linear = stability_margins(pid, env)
    for axis in ("roll", "yaw"):
        m = response_margins(measured["frequencies_rad_s"], measured[axis]["response"])
        for key in ("delay_margin_s", "phase_margin_deg"):
            assert m[key] == pytest.approx(linear[axis][key], rel=0.2), (axis, key)


def test_response_margins_read_a_known_loop():
    dt = 0.01
    loop = zoh_with_delay(np.zeros((1, 1)), [10.0], np.ones((1, 1)), dt, 2 * dt)  # 10/s with 2 steps of delay
    w = np.geomspace(1.0, 300.0, 120)
    got = response_margins(w, frequency_response(loop, w))
    exact = loop_margins(loop)
    for key in ("delay_margin_s", "phase_margin_deg", "crossover_rad_s", "gain_margin_db"):
        assert got[key] == pytest.approx(exact[key], rel=1e-2), key


def test_delay_tolerance_finds_the_pids_limit_on_a_coarse_sweep():
    pid = CascadePID.from_env(_env())
    short = make_scenario("default", episode_seconds=4.0)
    tol = delay_tolerance(pid, short, seeds=[10000, 10001], max_ms=50.0)
    assert not tol["censored"] and 0.0 < tol["tolerance_s"] <= tol["stable_s"]
    assert tol["extra_ms"][:3] == [0.0, 2.5, 5.0]
    first_bad = tol["extra_ms"][len(tol["rmse_mean_deg"]) - 1]
    assert tol["crashed"][-1] > 0 and first_bad / 1e3 == pytest.approx(tol["stable_s"] + 0.0025)


class _Recurrent:
    """A policy whose state is a tuple (like an LSTM's), with no way to flatten it."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        return np.zeros((len(obs), 3), np.float32), (np.zeros((1, len(obs), 4)), np.zeros((1, len(obs), 4)))


class _Stochastic:
    def __init__(self):
        self.rng = np.random.default_rng(0)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.rng.normal(size=(len(np.atleast_2d(observation)), 3)).astype(np.float32), state


def test_a_policy_that_cannot_be_linearized_says_why():
    obs = np.zeros(19)
    obs[18] = 1.0
    with pytest.raises(NotLinearizable, match="state is a tuple"):
        finite_difference_jacobians(_Recurrent(), obs, _Recurrent().predict(obs[None])[1])
    with pytest.raises(NotLinearizable, match="not deterministic"):
        finite_difference_jacobians(_Stochastic(), obs, None)


def test_evaluation_carries_every_policys_margins():
    from quad_attitude_env.evaluation import evaluate
    from quad_attitude_env.evaluation.reports import run_configuration, short_summary, summarize, summary_markdown

    env = _env()
    hand = CascadePID.from_env(env, "hand")
    results = evaluate({"pid": "pid", "hand": hand, "zero": "zero"}, scenario="default", seeds=[0], margins=True)
    section = summarize(results, n_boot=10)["stability_margins"]
    assert section["nominal_latency_s"] == pytest.approx(0.007, abs=1e-15)
    assert set(section["policies"]) == {"pid", "hand", "zero"}  # every policy, the open loop included
    for axis, m in stability_margins(CascadePID.from_env(env), env).items():
        assert section["policies"]["pid"][axis]["delay_margin_s"] == pytest.approx(m["delay_margin_s"], rel=1e-9)
    assert section["worst"]["zero"]["crossover_rad_s"] != section["worst"]["zero"]["crossover_rad_s"]  # NaN: L = 0
    summary = summarize(results, n_boot=10)
    md = summary_markdown(results, summary, run_configuration(results))
    pm = section["policies"]["pid"]["yaw"]["phase_margin_deg"]
    assert "## Stability margins" in md and f"| `pid` | yaw | {pm:.3g} |" in md
    assert "DM ms" in short_summary(results, summary)
    assert not evaluate(["zero"], scenario="default", seeds=[0], episode_seconds=0.1).margins  # off by default


@pytest.mark.parametrize("name", ["pid", "residual_pid"])
def test_an_exported_c_policy_has_the_margins_of_the_python_one(name, tmp_path):
    from agents.export.build import CPolicy, build_shared, compiler
    from agents.export.writer import export
    from quad_attitude_env.evaluation import make_policy

    if compiler() is None:
        pytest.skip("no host C compiler (gcc) installed")
    env = _env()
    policy = make_policy(name, env)
    c_path = [p for p in export(policy, name, "c", tmp_path) if p.suffix == ".c"][0]
    cpolicy = CPolicy(build_shared(c_path))  # float32 arithmetic, its state an opaque C struct
    python, c = stability_margins(policy, env), stability_margins(cpolicy, env)
    for axis, m in python.items():  # absolute bounds: residual_pid's roll loop has 3° and 1 ms of margin
        assert c[axis]["closed_loop_stable"] == m["closed_loop_stable"]
        assert c[axis]["delay_margin_s"] == pytest.approx(m["delay_margin_s"], abs=5e-4), axis
        assert c[axis]["phase_margin_deg"] == pytest.approx(m["phase_margin_deg"], abs=3.0), axis
        assert c[axis]["crossover_rad_s"] == pytest.approx(m["crossover_rad_s"], rel=2e-2), axis
