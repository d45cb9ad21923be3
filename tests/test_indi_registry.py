"""INDI reaches every consumer through its one registration (controllers/indi.py: ``LAW``), as the plug-in law of
tests/test_plugin_controller.py does: the policy names, both suites, the tuner, the margins, C export (alone and
as a residual's base), ONNX export as a residual's base, the residual bases and the trade-off presets. Nothing
outside controllers/indi.py names it (beyond the built-ins' import line in controllers/__init__.py)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from controllers.indi import LAW, INDIController
from quad_attitude_env.env import QuadAttitudeEnv


def test_its_registration_is_the_law_named_indi():
    from controllers.laws import LAWS, law_named, law_of

    assert LAWS["indi"] is LAW and law_named("indi").cls is INDIController
    assert law_of(INDIController.from_env(QuadAttitudeEnv())) is LAW
    assert dict(LAW.policies) == {"indi": "tuned", "indi_margins": "margins"}


def test_its_names_are_builtin_and_evaluate_beside_the_pid():
    from quad_attitude_env.evaluation import available_policies, evaluate, make_policy
    from quad_attitude_env.evaluation.registry import BUILTIN_POLICIES, CONTROLLER_POLICIES

    for name, preset in LAW.policies.items():
        assert name in BUILTIN_POLICIES and name in CONTROLLER_POLICIES and name in available_policies()
        policy = make_policy(name)
        assert isinstance(policy, INDIController)
        assert policy.params == INDIController.from_env(QuadAttitudeEnv(), preset).params
    results = evaluate(["indi", "pid"], scenario="default", seeds=range(2), episode_seconds=2.0)
    assert np.all(np.isfinite(results.column("rmse_mean_deg", policy="indi")))


def test_it_runs_in_both_suites(tmp_path):
    from quad_attitude_env.evaluation.robustness import run_suite
    from quad_attitude_env.perturbations import ROBUSTNESS_AXES, stress_cells

    robust = run_suite(["indi"], tmp_path / "r", axes=ROBUSTNESS_AXES[:1], seeds=range(1))
    stress = run_suite(["indi"], tmp_path / "s", combinations=stress_cells(2), seeds=range(1))
    for cells in (robust, stress):
        assert len(cells) >= 2 and all(c["rows"][0]["policy"] == "indi" for c in cells.values())


def test_the_tuner_searches_its_space(tmp_path):
    from controllers.tuning import SPACES, TuningConfig, open_study, run_trials

    assert SPACES["indi"] is LAW.space and LAW.space.controller is INDIController
    config = TuningConfig(controller="indi", episodes=1, episode_seconds=1.0, criterion="margins")
    study = open_study(f"sqlite:///{tmp_path}/s.db", "indi-test", config, seed=0)
    run_trials(study, config, n_trials=1, batch=1, log=lambda _: None)
    assert len(study.trials) == 1


def test_its_margins_are_the_generic_linearization_of_its_jacobians():
    from controllers.linear import linear_margins
    from controllers.margins import analytic_margins

    env = QuadAttitudeEnv("default")
    ctrl = INDIController.from_env(env, "margins")
    m, generic = analytic_margins(ctrl, env), linear_margins(ctrl, env, disk=False)
    for axis in ("roll", "pitch", "yaw"):
        assert m[axis]["closed_loop_stable"] and m[axis]["delay_margin_s"] > 0.015
        assert m[axis]["phase_margin_deg"] == pytest.approx(generic[axis]["phase_margin_deg"], rel=1e-9)


def test_it_is_a_residual_base_and_a_trade_off_preset():
    from agents.commands.tune import trade_off_policies
    from agents.residual_policy import BASE_PRESETS, BASES, make_base

    assert "indi" in BASES and set(BASE_PRESETS["indi"]) == {"hand", "margins", "tuned"}
    assert isinstance(make_base(QuadAttitudeEnv(), "indi", "tuned"), INDIController)
    presets = trade_off_policies()
    assert presets["indi"] == "indi" and presets["indi_margins"] == "indi_margins"
    assert presets["indi_hand"] == ("indi", "hand")


def _residual_on_it(**overrides):
    from agents.residual_policy import ResidualPolicy
    from quad_attitude_env.evaluation import make_policy

    shipped = make_policy("residual_pid")  # a memoryless network; here on the INDI base
    base = INDIController.from_env(QuadAttitudeEnv(), "tuned", **overrides)
    return ResidualPolicy(base, shipped.agent, shipped.beta, shipped.include_base_action)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no host C compiler")
def test_c_export_flies_like_python_alone_and_under_a_residual(tmp_path):
    from agents.export import parity
    from agents.export.build import CPolicy, build_shared
    from agents.export.writer import export
    from quad_attitude_env.evaluation import make_policy

    for name, policy in (("indi", make_policy("indi")), ("residual_indi", _residual_on_it())):
        c_path = [p for p in export(policy, name, "c", tmp_path) if p.suffix == ".c"][0]
        r = parity.check(policy, CPolicy(build_shared(c_path)), "default", range(2), name)
        assert r.replay_action_diff <= parity.REPLAY_TOL and r.passed, r.row()


@pytest.mark.parametrize(
    ("scenario", "overrides"),
    [("default", {}), ("hard", {}), ("default", {"delay_s": 0.015, "filter_order": 3})],  # a fractional delay
)
def test_a_residual_on_it_exports_to_onnx_and_flies_like_python(scenario, overrides):
    """INDI's ``onnx_law`` is its registered ONNX form: a residual on it replays its own actions through
    onnxruntime (a refused or wrong base law fails here)."""
    pytest.importorskip("onnxruntime")
    from agents.export import parity
    from agents.export.onnx_graph import OnnxPolicy, onnx_model
    from agents.export.writer import Recording
    from quad_attitude_env.rollout import rollout_batch

    assert LAW.onnx_law is not None
    policy = _residual_on_it(**overrides)
    rec = Recording(policy)
    trajs = rollout_batch(rec, seeds=range(2), scenario=scenario, record="metrics")
    assert parity.replay(OnnxPolicy(onnx_model(policy, "residual_indi")), rec, [len(t.time) for t in trajs]) <= 1e-5
