"""The INDI attitude controller (controllers/indi.py): law, parameters, linearization, export and consumers."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.indi import INDIController, INDIParams, float32_law
from quad_attitude_env.env import QuadAttitudeEnv
from quad_attitude_env.task import OBS_DIM, OBS_SLICES


@pytest.fixture(scope="module")
def env():
    e = QuadAttitudeEnv("default")
    yield e
    e.close()


def _fly(ctrl, env, seed=3, steps=200):
    obs, _ = env.reset(seed=seed)
    state, trace = None, []
    for _ in range(steps):
        trace.append((obs.copy(), state))
        action, state = ctrl.predict(obs, state)
        obs, _, terminated, truncated, _ = env.step(action)
        assert not terminated
    return obs, state, trace


@pytest.mark.parametrize(
    "field, value",
    [("att_p", -1.0), ("rate_p", 0.0), ("g_scale", (1.0, 0.0, 1.0)), ("filter_hz", -3.0), ("rate_max", 0.0),
     ("filter_order", 0), ("filter_order", 5), ("filter_order", 1.5), ("delay_s", -0.001), ("rotor_tau", 0.0),
     ("feedforward", "yes"), ("att_p", (1.0, 2.0))],
)  # fmt: skip
def test_params_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        INDIParams(**{field: value})


def test_unknown_field_and_delay_bound(env):
    with pytest.raises(ValueError, match="gain_typo"):
        INDIParams.from_dict({"gain_typo": 1.0})
    with pytest.raises(ValueError, match="delay_s"):
        INDIController.from_env(env, "hand", delay_s=0.05)
    with pytest.raises(ValueError, match="unknown INDI preset"):
        INDIController.from_env(env, "nope")


def test_from_env_reads_the_rotor_lag_and_the_effectiveness(env):
    c = INDIController.from_env(env, "hand", g_scale=2.0)
    base = env.unwrapped
    assert c.params.rotor_tau == base.scenario.params.motor_tau
    np.testing.assert_allclose(c._gains["inv_g"], np.asarray(base.scenario.params.inertia) / base.torque_scale / 2)
    assert INDIController.from_env(env, "hand", rotor_tau=0.05).params.rotor_tau == 0.05


@pytest.mark.parametrize("kw", [{}, {"delay_s": 0.013, "filter_order": 3}, {"feedforward": False, "delay_s": 0.005}])
def test_one_env_path_is_bit_identical_to_the_batch_path(env, kw):
    c = INDIController.from_env(env, "hand", **kw)
    obs, _ = env.reset(seed=5)
    s1 = s2 = None
    for _ in range(150):
        a1, s1 = c.predict(obs, s1)
        a2, s2 = c.predict(obs[None], s2)
        assert np.array_equal(a1, a2[0]) and np.array_equal(s1, s2)
        obs, *_ = env.step(a1)
    assert a1.dtype == np.float32 and env.action_space.contains(a1)


def test_stacked_rows_match_single_controllers(env):
    a = INDIController.from_env(env, "hand")
    b = INDIController.from_env(env, "hand", rate_p=20.0, filter_hz=(9.0, 9.0, 30.0), g_scale=1.5)
    stacked = INDIController.stack([a, b], repeats=2)
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    sa = sb = ss = None
    for _ in range(5):
        act, ss = stacked.predict(obs, ss)
        xa, sa = a.predict(obs[:2], sa)
        xb, sb = b.predict(obs[2:], sb)
        np.testing.assert_array_equal(act, np.concatenate([xa, xb]))
        obs = obs + 0.01


def test_rejects_a_constant_torque_disturbance_without_an_integrator():
    """The incremental law's implicit integral action: on a rigid body with the modelled rotor lag, a constant
    unmodelled torque leaves no steady-state angle error (the disturbance is what ω̇_f − G·u_f measures)."""
    dt, inertia, scale, tau_m = 0.01, np.array([0.02, 0.02, 0.04]), np.array([1.0, 1.0, 0.3]), 0.03
    c = INDIController(INDIParams(rotor_tau=tau_m), dt=dt, torque_scale=scale, inertia=inertia)
    dist = np.array([0.2, -0.15, 0.05])  # N·m, 20 % of roll authority
    theta, w, torque, prev, state = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), None
    sub = 20
    for k in range(600):
        obs = np.zeros(OBS_DIM)
        obs[OBS_SLICES["angles"]], obs[OBS_SLICES["rates"]] = theta, w
        obs[OBS_SLICES["angle_error"]], obs[OBS_SLICES["prev_action"]] = -theta, prev
        obs[OBS_SLICES["time"]] = k * dt
        action, state = c.predict(obs, state)
        prev = action.astype(float)
        for _ in range(sub):
            h = dt / sub
            torque += h / tau_m * (prev - torque)
            w = w + h * (scale * torque + dist) / inertia
            theta = theta + h * w
    assert np.abs(theta).max() < 1e-4
    np.testing.assert_allclose(prev, -dist / scale, atol=1e-3)


def test_jacobians_are_the_law_differentiated(env):
    """The analytic Jacobians against central differences of the law itself in float64 (affine: exact up to
    rounding), at a point flown on default (feedforward, nonzero errors, fractional delay, order 3)."""
    c = INDIController.from_env(env, "hand", delay_s=0.013, filter_order=3)
    obs, state, _ = _fly(c, env, steps=120)
    obs = np.asarray(obs, dtype=float)
    jac = c.jacobians(obs, state)
    mem = state.reshape(-1).astype(float)
    s = mem.size
    h = 1e-7

    def f(o, m):
        a, new = c._law_rows(o[None, :], m[None, :].copy())
        return a[0], new[0]

    def check(x, n, at, to_action, to_memory):
        """Central differences over the first ``n`` entries of ``x`` (``at(x)`` the law's inputs)."""
        for i in range(n):
            up, dn = x.copy(), x.copy()
            up[i] += h
            dn[i] -= h
            (au, mu), (ad, md) = f(*at(up)), f(*at(dn))
            np.testing.assert_allclose((au - ad) / (2 * h), to_action[:, i], atol=1e-6, rtol=1e-6)
            np.testing.assert_allclose((mu - md)[:-1] / (2 * h), to_memory[:-1, i], atol=1e-6, rtol=1e-6)

    check(obs, OBS_DIM, lambda o: (o, mem), jac.d, jac.b)
    check(mem, s - 1, lambda m: (obs, m), jac.c, jac.a)


def test_margins_through_the_linearizable_protocol(env):
    from controllers.linear import finite_difference_jacobians, linear_margins

    c = INDIController.from_env(env, "hand")
    own = linear_margins(c, env, disk=False)

    class BlackBox:
        def predict(self, *a, **k):
            return c.predict(*a, **k)

    boxed = linear_margins(BlackBox(), env, disk=False)
    for axis in ("roll", "pitch", "yaw"):
        assert own[axis]["closed_loop_stable"]
        assert own[axis]["delay_margin_s"] == pytest.approx(boxed[axis]["delay_margin_s"], rel=2e-3)
    assert finite_difference_jacobians(c, np.zeros(OBS_DIM) + 0.1, None).d.shape == (3, OBS_DIM)


def test_float32_law_tracks_the_float64_law(env):
    c = INDIController.from_env(env, "hand", delay_s=0.004)
    _, _, trace = _fly(c, env, steps=300)
    st32 = np.zeros((1, c.state_dim - 1), np.float32)
    worst = 0.0
    for k, (obs, _) in enumerate(trace):
        a64, _ = c.predict(obs, trace[k][1])
        a32, st32 = float32_law(c, obs[None], st32, np.array([k == 0]))
        worst = max(worst, float(np.abs(a32[0] - a64).max()))
    assert worst < 1e-4


@pytest.mark.parametrize("kw", [{"delay_s": 0.006}, {"delay_s": 0.0, "filter_order": 1}, {"feedforward": False}])
def test_c_block_matches_the_float32_law(env, tmp_path, kw):
    """The generated C, compiled with the host compiler, against :func:`float32_law` on a flown trace."""
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    c = INDIController.from_env(env, "hand", **kw)
    hdr, src = c.c_program("indi_test")
    (tmp_path / "indi_test.h").write_text(hdr)
    (tmp_path / "indi_test.c").write_text(src)
    _, _, trace = _fly(c, env, steps=200)
    obs = np.stack([o for o, _ in trace]).astype(np.float32)
    (tmp_path / "obs.bin").write_bytes(obs.tobytes())
    main = f"""#include <stdio.h>
#include <stdlib.h>
#include "indi_test.h"
int main(void) {{
    FILE *f = fopen("{tmp_path}/obs.bin", "rb"); float o[QA_OBS_DIM], a[3];
    void *s = calloc(1, qa_state_size()); qa_reset(s);
    while (fread(o, sizeof(float), QA_OBS_DIM, f) == QA_OBS_DIM) {{
        qa_step(s, o, a); fwrite(a, sizeof(float), 3, stdout); }}
    return 0; }}
"""
    (tmp_path / "main.c").write_text(main)
    exe = tmp_path / "run"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]
    sources = [str(tmp_path / "main.c"), str(tmp_path / "indi_test.c")]
    subprocess.run([cc, *flags, "-o", str(exe), *sources, "-lm"], check=True)
    out = np.frombuffer(subprocess.run([str(exe)], check=True, capture_output=True).stdout, np.float32).reshape(-1, 3)
    st = np.zeros((1, c.state_dim - 1), np.float32)
    ref = []
    for k in range(len(obs)):
        a, st = float32_law(c, obs[k : k + 1], st, np.array([k == 0]))
        ref.append(a[0])
    np.testing.assert_allclose(out, np.array(ref), atol=2e-5)


def test_desired_rates_and_prev_action_columns(env):
    c = INDIController.from_env(env, "hand")
    obs = np.zeros((1, OBS_DIM))
    obs[0, OBS_SLICES["angle_error"]] = (0.01, -0.02, 0.03)
    np.testing.assert_allclose(c.desired_rates(obs)[0], np.asarray(c.params.att_p) * (0.01, -0.02, 0.03))
    # at rest, the action of a started controller with a modelled torque of a is a: the increment is zero
    obs[0, OBS_SLICES["angle_error"]] = 0.0
    obs[0, OBS_SLICES["time"]] = 1.0
    obs[0, OBS_SLICES["prev_action"]] = 0.2
    state = None
    for _ in range(400):
        action, state = c.predict(obs, state, episode_start=np.array([state is None]))
    np.testing.assert_allclose(action[0], 0.2, atol=1e-5)


def test_tuner_margins_match_the_generic_linear_margins(env):
    """The tuner's per-trial margins (controllers.margins.analytic_margins: a law without an analytic loop goes to
    the generic linearization, here through INDI's own Jacobians) are the generic linear margins at the hover point."""
    from controllers.linear import linear_margins
    from controllers.margins import analytic_margins
    from controllers.tuning import SPACES, controller_args

    space = SPACES["indi"]
    scenario = env.unwrapped.scenario
    ctrl = space.controller(space.params_of(space.start_values()), **controller_args(scenario))
    fast, full = analytic_margins(ctrl, scenario), linear_margins(ctrl, scenario, disk=False)
    for axis in ("roll", "pitch", "yaw"):
        for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "crossover_rad_s"):
            assert fast[axis][key] == pytest.approx(full[axis][key], rel=1e-6), (axis, key)


def test_pid_with_the_disturbance_observer(env):
    from controllers.indi import PIDDisturbanceObserver
    from controllers.pid import CascadePID

    pid = CascadePID.from_env(env, "hand")
    dob = PIDDisturbanceObserver(CascadePID.from_env(env, "hand"), INDIController.from_env(env, "hand"))
    obs, _ = env.reset(seed=1)
    a_dob, state = dob.predict(obs)
    a_pid, _ = pid.predict(obs)
    np.testing.assert_array_equal(a_dob, np.clip(a_pid, -1, 1))  # fresh: the estimate starts at zero
    for _ in range(50):
        obs, *_ = env.step(a_dob)
        a_dob, state = dob.predict(obs, state)
    assert a_dob.shape == (3,) and a_dob.dtype == np.float32 and state.shape == (1, 7 + dob.estimator.state_dim)
