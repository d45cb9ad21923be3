"""A classical law declared in this test file alone, registered in one call, reaches every consumer: the
evaluation by name, both suites, the tuner, C and ONNX export (with parity), the margins and the residual bases.
Nothing outside this file names it (docs/extending.md, "A controller")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pytest

from controllers import onnx_ops as ox
from controllers.base import ERR_COL, RATE_COL, ArrayOps, BatchController, FloatOps, ParamsMixin, check_nonneg
from controllers.c_source import CBlock, c_array, c_float, per_axis
from controllers.laws import Law, register, unregister
from controllers.space import RP, YAW, SearchSpace
from quad_attitude_env.task import OBS_SLICES


# ---- the law: one module's worth ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PParams(ParamsMixin):
    """A P-only cascade: rate setpoint K_att·z1, torque command K_rate·(setpoint − ω) (accel units)."""

    VECTOR_FIELDS: ClassVar[tuple[str, ...]] = ("att_p", "rate_p")

    att_p: Any = (6.0, 6.0, 3.0)
    """Attitude P gain [1/s]."""
    rate_p: Any = (25.0, 25.0, 20.0)
    """Rate P gain [rad/s² per rad/s]."""
    units: str = "accel"

    def __post_init__(self) -> None:
        self._normalize_vectors()
        for name in self.VECTOR_FIELDS:
            check_nonneg(name, getattr(self, name))
        self._check_units()


class POnly(BatchController):
    """Memoryless: no state columns."""

    state_dim = 0
    GAINS = PParams.VECTOR_FIELDS
    PARAMS, PRESETS, DEFAULT_PRESET, LABEL = PParams, {"hand": PParams}, "hand", "P-only"

    def __init__(self, params: PParams | None = None, *, dt: float, torque_scale, inertia=None):
        self.params = params if params is not None else PParams()
        super().__init__(dt, torque_scale, inertia, self.params.units)
        self._gains = {k: np.asarray(getattr(self.params, k), dtype=float) for k in self.GAINS}
        self._pack()

    @staticmethod
    def _law(ops, z1, w, g):
        att_p, rate_p, scale = g
        return rate_p * (att_p * z1 - w) * scale

    def _law_rows(self, obs, state):
        return self._law(ArrayOps, obs[:, OBS_SLICES["angle_error"]], obs[:, OBS_SLICES["rates"]], self._g), state

    def _law_one(self, o, mem):
        return [self._law(FloatOps, o[ERR_COL + j], o[RATE_COL + j], g) for j, g in enumerate(self._g_axes)], mem


def p_c_block(ctrl: POnly, prefix: str) -> CBlock:
    g, p = per_axis(ctrl), prefix.upper()
    consts = c_array(f"{p}_ATT_P", g["att_p"]) + c_array(f"{p}_RATE_P", g["rate_p"])
    consts += c_array(f"{p}_OUT_SCALE", ctrl._out_scale)
    fn = f"""\
static void {prefix}_step({prefix}_state_t *s, int fresh, const float *obs, float action[3]) {{
    (void)s; (void)fresh;
    for (int j = 0; j < 3; ++j) {{
        const float sp = {p}_ATT_P[j] * obs[QA_ANGLE_ERROR + j];
        action[j] = qa_clip({p}_RATE_P[j] * (sp - obs[QA_RATES + j]) * {p}_OUT_SCALE[j], -1.0f, 1.0f);
    }}
}}
"""
    return CBlock(prefix, consts + f"/* dt {c_float(ctrl.dt)} */\n", "", fn, [f"{prefix}: P-only cascade"])


def p_onnx_law(g: ox.Graph, ctrl: POnly, obs: str, st: ox.State, fresh: str) -> str:
    k = ctrl._gains
    sp = g.bin("Mul", ox.block(g, obs, "angle_error"), k["att_p"])
    u = g.bin("Mul", g.bin("Mul", g.op("Sub", sp, ox.block(g, obs, "rates")), k["rate_p"]), ctrl._out_scale)
    return g.clip(u, -1.0, 1.0)


P_ONLY = Law(
    name="p_only",
    cls=POnly,
    policies={"p_only": "hand"},
    space=SearchSpace(controller=POnly, start=PParams(), dims=tuple((f, ax) for f in POnly.GAINS for ax in (RP, YAW))),
    c_block=p_c_block,
    onnx_law=p_onnx_law,
)  # no linear_row: its margins come from the generic linearization (controllers.linear)


@pytest.fixture(scope="module", autouse=True)
def registered():
    register(P_ONLY)  # the one registration
    yield
    unregister("p_only")


# ---- every consumer sees it ------------------------------------------------------------------------------
def test_it_is_a_builtin_policy_and_evaluates_beside_the_pid():
    from quad_attitude_env.evaluation import available_policies, evaluate, make_policy
    from quad_attitude_env.evaluation.registry import BUILTIN_POLICIES, CONTROLLER_POLICIES

    assert "p_only" in BUILTIN_POLICIES and "p_only" in CONTROLLER_POLICIES and "p_only" in available_policies()
    assert isinstance(make_policy("p_only"), POnly)
    results = evaluate(["p_only", "pid"], scenario="default", seeds=range(2), episode_seconds=2.0)
    assert np.all(np.isfinite(results.column("rmse_mean_deg", policy="p_only")))


def test_it_runs_in_both_suites(tmp_path):
    from quad_attitude_env.evaluation.robustness import run_suite
    from quad_attitude_env.perturbations import ROBUSTNESS_AXES, stress_cells

    robust = run_suite(["p_only"], tmp_path / "r", axes=ROBUSTNESS_AXES[:1], seeds=range(1))
    stress = run_suite(["p_only"], tmp_path / "s", combinations=stress_cells(2), seeds=range(1))
    for cells in (robust, stress):
        assert len(cells) >= 2 and all(c["rows"][0]["policy"] == "p_only" for c in cells.values())


def test_the_tuner_searches_its_space_and_exports_the_best(tmp_path):
    import json

    from controllers.tuning import SPACES, TuningConfig, export_best, open_study, run_trials

    assert SPACES["p_only"] is P_ONLY.space
    config = TuningConfig(controller="p_only", episodes=1, episode_seconds=1.0, criterion="margins")
    url = f"sqlite:///{tmp_path}/s.db"
    study = open_study(url, "p-test", config, seed=0)
    run_trials(study, config, n_trials=2, batch=2, log=lambda _: None)
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"controllers": {}}))
    try:
        entry = export_best(url, "p-test", out=gains, validation_episodes=1)
    except ValueError as exc:  # no feasible trial in two: the search still ran on its space
        assert "feasible" in str(exc)
    else:
        assert PParams.from_dict(entry["params"]).att_p


def test_its_margins_come_from_the_generic_linearization():
    from controllers.margins import analytic_margins
    from quad_attitude_env.env import QuadAttitudeEnv
    from quad_attitude_env.evaluation import evaluate

    env = QuadAttitudeEnv("default")
    m = analytic_margins(POnly.from_env(env), env)
    assert set(m) == {"roll", "pitch", "yaw"} and all(a["delay_margin_s"] > 0 for a in m.values())
    results = evaluate(["p_only"], scenario="default", seeds=range(1), episode_seconds=1.0, margins=True)
    assert results.margins["policies"]["p_only"]["roll"]["delay_margin_s"] == pytest.approx(m["roll"]["delay_margin_s"])


def _residual_on_it():
    from agents.residual_policy import ResidualPolicy
    from quad_attitude_env.evaluation import make_policy

    shipped = make_policy("residual_pid")  # a memoryless network; here on the P-only base
    from quad_attitude_env.env import QuadAttitudeEnv

    base = POnly.from_env(QuadAttitudeEnv())
    return ResidualPolicy(base, shipped.agent, shipped.beta, shipped.include_base_action)


def test_it_is_a_residual_base():
    from agents.residual_policy import BASE_PRESETS, BASES, make_base
    from quad_attitude_env.env import QuadAttitudeEnv

    assert "p_only" in BASES and BASE_PRESETS["p_only"] == ("hand",)
    assert isinstance(make_base(QuadAttitudeEnv(), "p_only", "hand"), POnly)


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="no host C compiler")
def test_c_export_flies_like_python(tmp_path):
    from agents.export import parity
    from agents.export.build import CPolicy, build_shared
    from agents.export.writer import export
    from quad_attitude_env.evaluation import make_policy

    for name, policy in (("p_only", make_policy("p_only")), ("residual_p", _residual_on_it())):
        c_path = [p for p in export(policy, name, "c", tmp_path) if p.suffix == ".c"][0]
        r = parity.check(policy, CPolicy(build_shared(c_path)), "default", range(2), name)
        assert r.replay_action_diff <= parity.REPLAY_TOL and r.passed, r.row()


def test_onnx_export_agrees_with_predict():
    pytest.importorskip("onnxruntime")
    from agents.export import parity
    from agents.export.onnx_graph import OnnxPolicy, onnx_model
    from agents.export.writer import Recording
    from quad_attitude_env.rollout import rollout_batch

    policy = _residual_on_it()
    rec = Recording(policy)
    trajs = rollout_batch(rec, seeds=range(2), scenario="default", record="metrics")
    assert parity.replay(OnnxPolicy(onnx_model(policy, "residual_p")), rec, [len(t.time) for t in trajs]) <= 1e-5


def test_a_base_without_an_onnx_form_is_refused_not_exported_as_another_law():
    from agents.export.onnx_graph import onnx_model
    from quad_attitude_env.env import QuadAttitudeEnv

    no_onnx = type("POnlyNoOnnx", (POnly,), {})
    register(Law(name="p_only_no_onnx", cls=no_onnx))
    try:
        policy = _residual_on_it()
        policy.base = no_onnx.from_env(QuadAttitudeEnv())
        with pytest.raises(TypeError, match="no ONNX form"):
            onnx_model(policy, "x")
    finally:
        unregister("p_only_no_onnx")
