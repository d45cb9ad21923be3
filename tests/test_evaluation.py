"""The evaluation loop: identical seeds, determinism, outputs."""

import os

import numpy as np
import pytest
from rows import same_rows

from quad_attitude_env.columns import EPISODE_COLUMNS
from quad_attitude_env.env import QuadAttitudeEnv
from quad_attitude_env.evaluation import Trajectory, evaluate, rollout

FAST = {"episode_seconds": 0.5}


def _require(module: str, attr: str):
    """Import ``module`` and check it has ``attr``, or skip the test."""
    mod = pytest.importorskip(module)
    if not hasattr(mod, attr):
        pytest.skip(f"{module}.{attr} not available")
    return mod


class ZeroPolicy:
    """Always commands zero torque."""

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.zeros((len(obs), 3), dtype=np.float32), state


class PDPolicy:
    """Attitude PD on the observed error; counts its calls in ``state`` and exposes desired rates."""

    def desired_rates(self, obs, state):
        return 5.0 * np.atleast_2d(obs)[:, 12:15]

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        obs = np.atleast_2d(obs)
        if state is None or episode_start[0]:
            state = {"calls": 0}
        state = {"calls": state["calls"] + 1}
        e, w = obs[:, 12:15], obs[:, 3:6]
        action = np.array([0.2, 0.2, 0.05]) * e - np.array([0.04, 0.04, 0.01]) * w
        return np.clip(action, -1, 1).astype(np.float32), state


def test_rollout_records_every_step():
    env = QuadAttitudeEnv("seed", **FAST)
    traj = rollout(PDPolicy(), env, seed=3, name="pd")
    assert isinstance(traj, Trajectory)
    n = env.unwrapped.task.n_steps
    assert traj.truncated and not traj.terminated
    for key in ("euler", "reference", "reference_rates", "angle_error", "rates", "torque", "torque_cmd", "action"):
        assert getattr(traj, key).shape == (n, 3), key
    assert traj.rotor_rpm.shape == (n, 4) and traj.reward.shape == (n,)
    assert traj.desired_rates.shape == (n, 3)
    np.testing.assert_allclose(traj.time, env.unwrapped.dt * np.arange(1, n + 1))
    t, err, which = traj.rate_error()
    assert which == "alpha1" and err.shape == (n - 1, 3) and t.shape == (n - 1,)


def test_fingerprint_equal_across_policies_different_across_seeds():
    res = evaluate({"zero": ZeroPolicy(), "pd": PDPolicy()}, "default", seeds=range(3), **FAST)
    fz, fp = res.column("fingerprint", "zero"), res.column("fingerprint", "pd")
    assert list(fz) == list(fp)
    assert len(set(fz)) == 3
    assert list(res.column("seed", "pd")) == [0, 1, 2]
    for row in res.rows:
        assert set(EPISODE_COLUMNS) <= set(row)
    assert res.column("rate_reference", "zero")[0] == "reference"
    assert res.column("rate_reference", "pd")[0] == "alpha1"
    assert len(res.trajectories["pd"]) == 3 and len(res.wall_times["zero"]) == 3


def test_two_runs_identical_and_jobs_do_not_matter():
    a = evaluate({"pd": PDPolicy()}, "default", seeds=[5, 6], **FAST)
    b = evaluate({"pd": PDPolicy()}, "default", seeds=[5, 6], **FAST)
    c = evaluate({"pd": PDPolicy()}, "default", seeds=[5, 6], jobs=2, **FAST)
    assert same_rows(a.rows, b.rows) and same_rows(b.rows, c.rows)


def test_policy_cannot_change_the_exogenous_stream():
    # a crashing policy and a stabilizing one see the same disturbance sequence
    a = evaluate({"zero": ZeroPolicy(), "pd": PDPolicy()}, "default", seeds=[1], episode_seconds=0.3)
    dz, dp = a.trajectories["zero"][0].disturbance, a.trajectories["pd"][0].disturbance
    m = min(len(dz), len(dp))
    np.testing.assert_array_equal(dz[:m], dp[:m])


def test_errors_are_clear():
    with pytest.raises(ValueError):
        evaluate({}, "default", seeds=[0])
    with pytest.raises(ValueError, match="scenario"):
        evaluate({"z": ZeroPolicy()}, "nope", seeds=[0])

    class Broken:
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            raise ValueError("bad shapes")

    from quad_attitude_env.evaluation import PolicyError

    with pytest.raises(PolicyError, match=r"'broken' failed in episode 0 \(seed 7\).*bad shapes"):
        evaluate({"broken": Broken()}, "default", seeds=[7], **FAST)


def test_ppn_pi_desired_rates_reconstructed_from_upsilon():
    controllers = _require("controllers", "PPNPICascade")

    env = QuadAttitudeEnv("seed", **FAST)
    ctrl = controllers.PPNPICascade.from_env(env, "paper")
    obs, _ = env.reset(seed=0)
    _, state = ctrl.predict(obs[None], None, np.array([True]))
    p = ctrl.params
    expected = np.asarray(p.lambda_p) * controllers.gamma(obs[12:15] / np.asarray(p.rho1_0))  # t = 0, ∫ = 0
    np.testing.assert_allclose(ctrl.desired_rates(obs[None], state)[0], expected, rtol=1e-9, atol=1e-12)


def test_episodes_csv_identical_across_runs(tmp_path):
    from quad_attitude_env.evaluation.reports import episodes_csv, write_outputs

    a = evaluate({"zero": ZeroPolicy(), "pd": PDPolicy()}, "default", seeds=[0, 1], **FAST)
    b = evaluate({"zero": ZeroPolicy(), "pd": PDPolicy()}, "default", seeds=[0, 1], **FAST)
    assert episodes_csv(a) == episodes_csv(b)
    p1 = write_outputs(a, tmp_path / "a", plots=False, n_boot=200)
    p2 = write_outputs(b, tmp_path / "b", plots=False, n_boot=200)
    assert open(p1["episodes.csv"], "rb").read() == open(p2["episodes.csv"], "rb").read()
    header = open(p1["episodes.csv"]).readline().strip().split(",")
    assert header == list(EPISODE_COLUMNS) and "wall_time_s" not in header


def test_summary_paired_and_paper_table():
    import json

    from quad_attitude_env.evaluation.reports import paper_table, summarize
    from quad_attitude_env.serialization import json_dumps

    res = evaluate({"zero": ZeroPolicy(), "pd": PDPolicy()}, "default", seeds=range(4), **FAST)
    s = summarize(res, n_boot=300)
    assert s == summarize(res, n_boot=300)  # deterministic bootstrap
    pair = s["paired"]["zero - pd"]
    assert pair["identical_inputs"]
    d = res.column("rmse_roll_deg", "zero") - res.column("rmse_roll_deg", "pd")
    assert pair["metrics"]["rmse_roll_deg"]["mean_diff"] == pytest.approx(d.mean())
    st = s["per_policy"]["pd"]["rmse_roll_deg"]
    assert st["mean_ci"][0] <= st["mean"] <= st["mean_ci"][1]
    json.loads(json_dumps(s))  # strict JSON (NaN -> null)
    table = paper_table(res, s)
    assert "Traditional PID" in table and "ours: pd" in table and "0.85" in table


def test_interrupted_write_leaves_no_partial_file(tmp_path, monkeypatch):
    from quad_attitude_env import provenance
    from quad_attitude_env.evaluation import reports as E

    res = evaluate({"zero": ZeroPolicy()}, "default", seeds=[0], **FAST)
    target = tmp_path / "episodes.csv"
    # no previous file: a failure mid-write leaves nothing behind (not even the temp file)
    real_fsync = os.fsync

    def boom(fd):
        raise KeyboardInterrupt("interrupted mid-write")

    monkeypatch.setattr(provenance.os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        provenance.atomic_write(target, E.episodes_csv(res))
    assert not target.exists() and list(tmp_path.iterdir()) == []
    # an existing file survives an interrupted rewrite intact
    monkeypatch.setattr(provenance.os, "fsync", real_fsync)
    provenance.atomic_write(target, "old contents\n")
    monkeypatch.setattr(provenance.os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        E.write_outputs(res, tmp_path, plots=False, n_boot=50)
    assert target.read_text() == "old contents\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episodes.csv"]


def test_cli_end_to_end(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "evaluate.py"
    out = tmp_path / "out"
    help_text = subprocess.run([sys.executable, str(script), "--help"], check=True, capture_output=True, text=True)
    for flag in ("--policies", "--scenario", "--episodes", "--seed-offset", "--out", "--paper-table", "--jobs"):
        assert flag in help_text.stdout
    policies = ["zero", "quad_attitude_env.evaluation.registry:ZeroPolicy"]
    cmd = [sys.executable, str(script), "--policies", *policies, "--scenario", "seed", "--episodes", "2"]
    cmd += ["--episode-seconds", "0.3", "--out", str(out), "--paper-table", "--quiet", "--n-boot", "100"]
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
    assert "Traditional PID" in proc.stdout
    names = {p.name for p in out.iterdir()}
    expected = {"episodes.csv", "summary.md", "summary.json", "paper_table.md", "metrics.png"}
    expected |= {
        f"fig{i}_{n}.png"
        for i, n in zip(
            range(2, 7), ["euler_tracking", "tracking_errors", "body_rates", "rate_errors", "control_inputs"]
        )
    }
    assert expected <= names
    assert not [n for n in names if n.endswith(".tmp")]
    rows = (out / "episodes.csv").read_text().strip().splitlines()
    assert len(rows) == 5 and rows[1].startswith("zero,0,0,")
    assert rows[1].split(",")[3:] == rows[3].split(",")[3:]  # the same policy twice: identical episodes
    for name in expected:
        assert (out / name).stat().st_size > 0


def test_residual_policy_reports_its_base_desired_rates_and_specs_in_workers():
    class Residual:
        def __init__(self):
            self.base, self.beta = PDPolicy(), 0.3

        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            action, state = self.base.predict(obs, state, episode_start)
            return action, state

    class Delegating(Residual):
        def desired_rates(self, obs, state):
            return self.base.desired_rates(obs, state)

    res = evaluate({"res": Delegating(), "silent": Residual()}, "default", seeds=[0], **FAST)
    assert res.rows[0]["rate_reference"] == "alpha1"
    assert res.rows[1]["rate_reference"] == "reference"  # the evaluation asks the policy, never its parts
    assert res.config["policies"]["res"]["beta"] == 0.3
    one = evaluate(["zero"], "default", seeds=[0, 1], **FAST)
    two = evaluate(["zero"], "default", seeds=[0, 1], jobs=2, **FAST)
    assert same_rows(one.rows, two.rows)


def test_builtin_policies_resolve_and_unknown_names_fail_clearly():
    from quad_attitude_env.evaluation import available_policies, make_policy

    env = QuadAttitudeEnv("seed", **FAST)
    names = available_policies()
    assert {"ppn_pi", "ppn_pi_tuned", "pid"} <= set(names)
    res = evaluate(["ppn_pi", "ppn_pi_tuned", "pid"], "seed", seeds=[0, 1], episode_seconds=0.3)
    assert len({tuple(res.column("fingerprint", p)) for p in res.policies}) == 1
    assert res.config["policies"]["ppn_pi"]["params"]["lambda_p"] == [5.0, 5.0, 1.5]  # the paper's gains
    assert res.column("rate_reference", "ppn_pi_tuned")[0] == "alpha1"
    with pytest.raises(ValueError, match="no_such_agent"):
        make_policy("no_such_agent", env)
    with pytest.raises(ValueError, match="cannot import"):
        make_policy("no_such_module:Thing", env)


def test_saved_agent_path_is_a_policy(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    _require("agents", "load_agent")
    env = QuadAttitudeEnv("default", **FAST)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, policy_kwargs={"net_arch": [8]}, device="cpu", seed=0)
    model.save(tmp_path / "model.zip")
    res = evaluate([str(tmp_path)], "default", seeds=[0, 1], **FAST)
    name = str(tmp_path)
    assert len(res.episodes(name)) == 2
    cfg = res.config["policies"][name]
    assert cfg["path"].endswith("model.zip") and len(cfg["sha256"]) == 64
    again = evaluate([str(tmp_path)], "default", seeds=[0, 1], **FAST)
    assert same_rows(again.rows, res.rows)  # deterministic actions


def test_settling_band_option():
    wide = evaluate({"pd": PDPolicy()}, "seed", seeds=[0], settling_band=1.0, episode_seconds=1.5)
    tight = evaluate({"pd": PDPolicy()}, "seed", seeds=[0], settling_band=1e-6, episode_seconds=1.5)
    assert wide.rows[0]["settled"] == 1 and wide.rows[0]["settling_time_s"] == pytest.approx(0.01)
    assert tight.rows[0]["settled"] == 0 and tight.rows[0]["settling_time_s"] == pytest.approx(1.5)
    assert wide.config["settling_band_rad"] == 1.0


def test_evaluation_package_api_and_columns():
    from quad_attitude_env import columns, evaluation
    from quad_attitude_env.evaluation import registry

    assert {"evaluate", "rollout", "make_policy"} <= set(evaluation.__all__)
    assert all(hasattr(evaluation, name) for name in evaluation.__all__)
    assert set(columns.METRIC_COLUMNS) < set(columns.EPISODE_COLUMNS) == set(columns.COLUMN_DOCS)
    assert [c for c in columns.EPISODE_COLUMNS if c in columns.METRIC_COLUMNS] == list(columns.METRIC_COLUMNS)
    assert registry.BUILTIN_POLICIES == registry.CONTROLLER_POLICIES + registry.LEARNED_POLICIES


class _EchoModel:
    """Stands in for an SB3 model: a fixed elementwise map of the observation's last three dims."""

    def __init__(self, dim: int):
        import gymnasium as gym

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (3,), np.float32)

    def predict(self, obs, deterministic=True):
        return 0.5 * np.tanh(np.asarray(obs)[..., -3:]), None


def test_vector_backend_equals_serial_on_every_metric():
    """All seeds of a policy as one batch on the vector env give the serial rows exactly (crashes masked)."""
    _require("controllers", "CascadePID")
    from agents.policy import LearnedAgent
    from agents.residual import ResidualPolicy, make_base
    from agents.wrappers import lag_coefficient
    from quad_attitude_env.evaluation.reports import episodes_csv

    env = QuadAttitudeEnv("hard", episode_seconds=1.0)
    stateful = LearnedAgent(_EchoModel(19 + 3 + 6), history_alpha=lag_coefficient(env.unwrapped.dt, 0.03))
    residual = ResidualPolicy(make_base(env, "pid", "hand"), stateful, beta=0.1)
    policies = {"pid": "pid", "ppn_pi": "ppn_pi", "zero": ZeroPolicy(), "pd": PDPolicy(), "residual": residual}
    runs = {b: evaluate(policies, "hard", seeds=range(5), backend=b, episode_seconds=1.0) for b in ("serial", "vector")}
    serial, vector = runs["serial"], runs["vector"]
    assert episodes_csv(serial) == episodes_csv(vector)
    assert same_rows(serial.rows, vector.rows)
    assert any(r["terminated"] for r in serial.rows) and not all(r["terminated"] for r in serial.rows)
    lengths = {r["steps"] for r in serial.rows}
    assert len(lengths) > 1  # episodes of different lengths in one batch
    for name in policies:
        for a, b in zip(serial.trajectories[name], vector.trajectories[name]):
            assert a.fingerprint == b.fingerprint and a.termination == b.termination
            np.testing.assert_array_equal(a.action, b.action)


def test_rollout_batch_takes_an_env_or_a_scenario():
    from quad_attitude_env import QuadAttitudeVectorEnv
    from quad_attitude_env.evaluation import rollout_batch

    venv = QuadAttitudeVectorEnv(2, "seed", autoreset_mode="DISABLED", **FAST)
    given = rollout_batch(PDPolicy(), venv, [3, 4], name="pd")
    built = rollout_batch(PDPolicy(), seeds=[3, 4], scenario="seed", name="pd", **FAST)
    single = rollout(PDPolicy(), QuadAttitudeEnv("seed", **FAST), 4, name="pd")
    np.testing.assert_array_equal(given[1].angle_error, single.angle_error)
    np.testing.assert_array_equal(built[1].angle_error, single.angle_error)
    assert [t.seed for t in given] == [3, 4] and [t.episode for t in built] == [0, 1]
    with pytest.raises(ValueError, match="autoreset"):
        rollout_batch(PDPolicy(), QuadAttitudeVectorEnv(2, "seed", **FAST), [3, 4])
    with pytest.raises(ValueError, match="num_envs"):
        rollout_batch(PDPolicy(), venv, [1, 2, 3])


def test_results_repr_is_short():
    res = evaluate({"pd": PDPolicy()}, "seed", seeds=[0, 1], **FAST)
    text = repr(res)
    assert text == "Results(scenario='seed', policies=['pd'], episodes=2, rows=2, trajectories=2)"
    assert "array" not in repr(res.trajectories["pd"][0])


def test_chirp_evaluation_draws_the_closed_loop_bode_figure():
    from quad_attitude_env.evaluation.plots import all_figures

    chirp = {"kind": "chirp", "chirp_hz": (0.5, 5.0), "amplitude_deg": (3.0, 3.0, 3.0)}
    res = evaluate(["pid"], "default", seeds=[0], reference=chirp, episode_seconds=4.0)
    figures = all_figures(res)
    assert figures["bode.png"][:4] == b"\x89PNG"
    assert "bode.png" not in all_figures(evaluate(["pid"], "default", seeds=[0], episode_seconds=0.5))


def test_summary_table_marks_never_settled_and_has_a_legend():
    """A policy that never settles shows — (not the episode length) as its settling time in the terminal table and
    in summary.md, a legend under the table says what every column is; summary.json keeps its numbers."""
    from quad_attitude_env.evaluation.reports import _fmt, run_configuration, short_summary, summarize, summary_markdown

    res = evaluate({"zero": ZeroPolicy(), "pid": "pid"}, "default", seeds=range(2), episode_seconds=3.0)
    assert not res.column("settled", "zero").any() and res.column("settled", "pid").all()
    summary = summarize(res, n_boot=50)
    assert np.isfinite(summary["per_policy"]["zero"]["settling_time_s"]["mean"])  # JSON: censored, numeric
    text = short_summary(res, summary)
    head, *rows = text.splitlines()
    width = 12  # the policy column (its names are shorter)
    cells = {r.split()[0]: [r[width + 1 + 11 * i : width + 11 * (i + 1)].strip() for i in range(9)] for r in rows[:2]}
    heads = [head[width + 1 + 11 * i : width + 11 * (i + 1)].strip() for i in range(9)]
    assert heads[4:6] == ["settle s", "settled"]
    assert cells["zero"][4:6] == ["—", "0%"]
    assert cells["pid"][4] == _fmt(float(np.mean(res.column("settling_time_s", "pid"))))
    assert cells["pid"][5] == "100%"
    legend = "\n".join(rows[2:])
    for words in ("RMSE: root mean square", "[deg]", "settle s: mean settling time of the episodes that settled",
                  "— = never settled within the episode", "effort: RMS of the commanded torque norm [N·m]",
                  "return: the sum of the env's reward over the episode", "crashed: share of episodes"):  # fmt: skip
        assert words in legend, words
    md = summary_markdown(res, summary, run_configuration(res))
    assert "| settling_time_s (settled episodes) | — | " in md and "— = never settled within the episode" in md
