"""Tests of controllers.tuning: search spaces, constraints, the study loop (fake rollouts), rollouts, export."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from controllers import CascadePID, PIDParams, PPNPIParams
from controllers.base import TUNED_GAINS_PATH, load_tuned
from controllers.tuning import (
    INFEASIBLE_COST,
    SPACES,
    SPAN,
    TUNING_CELLS,
    MarginConstraints,
    TuningConfig,
    cell_role,
    criterion_constraint_names,
    criterion_scores,
    export_best,
    feasible_trials,
    make_storage,
    margin_violations,
    open_study,
    rollout_costs,
    run_trials,
)

REPO = Path(__file__).resolve().parents[1]

# Feasible PID gains (every axis: PM > 45°, GM > 6 dB, DM > 15 ms beyond the 7 ms nominal latency of `default`),
# in the PID space's names.
FEASIBLE_PID = {"att_p_rp": 4.5, "att_p_yaw": 2.8, "rate_p_rp": 26.0, "rate_p_yaw": 15.0, "rate_i_rp": 35.0,
                "rate_i_yaw": 10.0, "rate_d_rp": 0.5, "rate_d_yaw": 0.05}  # fmt: skip


def margins_of(pm, gm, dm, stable=True):
    m = {"phase_margin_deg": pm, "gain_margin_db": gm, "delay_margin_s": dm, "crossover_rad_s": 1.0}
    return {axis: {**m, "closed_loop_stable": stable} for axis in ("roll", "pitch", "yaw")}


def test_margin_violations_are_normalized_distances_to_the_bounds():
    b = MarginConstraints()
    assert margin_violations(margins_of(90.0, 12.0, 0.03), b) == [-1.0, -1.0, -1.0] * 3
    assert margin_violations(margins_of(22.5, 3.0, 0.0075), b) == [0.5, 0.5, 0.5] * 3
    assert margin_violations(margins_of(45.0, math.inf, 0.015), b) == [0.0, -1.0, 0.0] * 3
    unstable = margins_of(60.0, 10.0, 0.05, stable=False)
    assert margin_violations(unstable, b) == [1.0] * 9  # no spectral radius given: the stability boundary
    for radius, value in ((1.0, 1.0), (1.25, 1.25), (7.0, 2.0)):
        graded = {axis: {**m, "spectral_radius": radius} for axis, m in unstable.items()}
        assert margin_violations(graded, b) == [value] * 9


@pytest.mark.parametrize("name", sorted(SPACES))
def test_search_space_is_centred_on_the_start_and_maps_back_to_it(name):
    space = SPACES[name]
    start = space.start_values()
    for key, dist in space.distributions().items():
        assert dist.log and math.sqrt(dist.low * dist.high) == pytest.approx(start[key], rel=1e-12)
        assert dist.high / dist.low == pytest.approx(SPAN**2)
    assert space.params_of(start) == space.start.replace(**space.fixed)


def test_ppn_pi_envelope_scale_multiplies_rho0_and_rho_inf():
    space = SPACES["ppn_pi"]
    p = space.params_of({**space.start_values(), "rho2_scale_rp": 0.5, "upsilon_max": 1.5})
    paper = PPNPIParams.paper()
    assert p.rho2_0 == (0.5 * paper.rho2_0[0], 0.5 * paper.rho2_0[1], paper.rho2_0[2])
    assert p.rho2_inf == (0.5 * paper.rho2_inf[0], 0.5 * paper.rho2_inf[1], paper.rho2_inf[2])
    assert p.upsilon_max == 1.5 and p.anti_windup and p.feedforward


class FakeRollout:
    """A deterministic stand-in for rollout_costs: cost = distance of the log-gains from FEASIBLE_PID."""

    def __init__(self):
        self.seen: list[PIDParams] = []

    def __call__(self, controllers, scenario, seeds, crash_penalty):
        target = SPACES["pid"].params_of(FEASIBLE_PID)
        costs = []
        for c in controllers:
            self.seen.append(c.params)
            d = sum(float(np.sum(np.log(np.divide(getattr(c.params, f), getattr(target, f))) ** 2))
                    for f in ("att_p", "rate_p", "rate_i", "rate_d"))  # fmt: skip
            costs.append(np.full(len(seeds), d))
        n = len(controllers)
        return {
            "cost": np.array(costs),
            "rmse_deg": np.zeros((n, len(seeds), 3)),
            "terminated": np.zeros((n, len(seeds))),
        }


@pytest.mark.parametrize("sampler", ["cmaes", "tpe"])
def test_study_rolls_out_only_feasible_trials_and_is_reproducible(tmp_path, sampler):
    config = TuningConfig(controller="pid", episodes=2, sampler=sampler, criterion="margins")
    params = []
    for run in range(2):
        study = open_study(f"sqlite:///{tmp_path}/s{run}.db", "s", config, seed=3)
        study.enqueue_trial(FEASIBLE_PID)
        fake = FakeRollout()
        run_trials(study, config, n_trials=12, batch=4, rollout=fake, log=lambda _: None)
        trials = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
        assert len(trials) == 12
        feasible = feasible_trials(study)
        assert len(fake.seen) == len(feasible) >= 1  # FEASIBLE_PID is feasible
        for t in trials:
            if max(t.user_attrs["constraints"]) > 0:
                assert t.value >= INFEASIBLE_COST
        assert trials[0].params == SPACES["pid"].start_values()  # the start is the first trial
        params.append([t.params for t in trials])
    assert params[0] == params[1]  # same seed, same storage content: same trials


def test_joining_a_study_with_another_config_is_refused(tmp_path):
    url = f"sqlite:///{tmp_path}/s.db"
    open_study(url, "s", TuningConfig(episodes=2), seed=0)
    open_study(url, "s", TuningConfig(episodes=2), seed=1)  # same config: joins
    with pytest.raises(ValueError, match="config"):
        open_study(url, "s", TuningConfig(episodes=3), seed=0)


def test_rollout_costs_equal_the_single_env_episode():
    config = TuningConfig(episodes=2, episode_seconds=2.0)
    scenario = config.make_scenario()
    env = gym.make("QuadAttitude-v0", scenario=scenario)
    ctrl = CascadePID.from_env(env)
    res = rollout_costs([ctrl, ctrl], scenario, [5, 6], crash_penalty=100.0)
    for m, seed in enumerate((5, 6)):
        obs, _ = env.reset(seed=seed)
        state, sq, n, done = None, np.zeros(3), 0, False
        while not done:
            action, state = ctrl.predict(obs, state)
            obs, _, terminated, truncated, info = env.step(action)
            sq, n, done = sq + info["angle_error"] ** 2, n + 1, terminated or truncated
        rmse = np.rad2deg(np.sqrt(sq / n))
        np.testing.assert_allclose(res["rmse_deg"][0, m], rmse, rtol=1e-9)
        np.testing.assert_allclose(res["rmse_deg"][1, m], rmse, rtol=1e-9)
        assert res["cost"][0, m] == pytest.approx(rmse.mean(), rel=1e-9)


def test_a_crash_costs_more_than_any_survivor():
    scenario = TuningConfig(episode_seconds=2.0).make_scenario()
    env = gym.make("QuadAttitude-v0", scenario=scenario)
    wrong_sign = CascadePID.from_env(env, PIDParams(att_p=6.5, rate_p=1e-6, rate_i=0.0, rate_d=0.0))
    res = rollout_costs([wrong_sign], scenario, [0, 1, 2, 3], crash_penalty=100.0)
    crashed = res["terminated"][0]
    assert crashed.sum() >= 2, "an almost open loop should mostly crash within 2 s on default"
    assert np.all(res["cost"][0, crashed] > 100.0)
    assert np.all(res["cost"][0, crashed] > res["cost"][0, ~crashed].max(initial=0.0))


def test_export_writes_the_best_feasible_trial_with_provenance(tmp_path):
    config = TuningConfig(controller="pid", episodes=1, episode_seconds=1.0, criterion="margins", seed_base=10_000)
    url = f"sqlite:///{tmp_path}/s.db"
    study = open_study(url, "pid-test", config, seed=0)
    study.enqueue_trial(FEASIBLE_PID)
    run_trials(study, config, n_trials=2, batch=2, log=lambda _: None)
    gains = tmp_path / "gains.json"
    shipped = {"controllers": {"pid_tuned": {"class": "CascadePID", "params": PIDParams().to_dict()}}}
    gains.write_text(json.dumps(shipped))
    entry = export_best(url, "pid-test", out=gains, validation_episodes=1)
    data = json.loads(gains.read_text())
    assert data["controllers"]["pid_nominal"] == shipped["controllers"]["pid_tuned"]  # kept as a named preset
    assert PIDParams.tuned(gains) == SPACES["pid"].params_of(FEASIBLE_PID)
    assert load_tuned("pid_tuned", gains) == entry["params"]
    for key in ("study", "trials", "budget", "tuning_seeds", "validation_seeds", "margins", "git_commit"):
        assert key in entry
    assert entry["trials"]["complete"] == 2 and entry["margins"]["yaw"]["phase_margin_deg"] >= 45.0


def test_tune_script_tunes_then_exports(tmp_path):
    script = [sys.executable, str(REPO / "scripts" / "tune_controllers.py")]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    config = TuningConfig(controller="pid", episodes=1, criterion="margins")  # as the CLI below
    study = open_study(url, "pid-margins-default-cmaes", config, seed=0)
    study.enqueue_trial(FEASIBLE_PID)
    tune = [
        *script,
        "--criterion",
        "margins",
        "--controller",
        "pid",
        "--n-trials",
        "3",
        "--episodes",
        "1",
        "--batch",
        "3",
        "--out",
        str(tmp_path),
    ]
    refused = subprocess.run(tune, capture_output=True, text=True, timeout=300, env=env)
    assert refused.returncode != 0 and "--force" in refused.stderr.strip().splitlines()[-1]  # an unrecorded optuna.db
    run = subprocess.run([*tune, "--force"], check=True, capture_output=True, text=True, timeout=300, env=env)
    assert "feasible in this batch" in run.stdout and "best feasible" in run.stdout  # start, FEASIBLE_PID, 1 more
    shipped = TUNED_GAINS_PATH.read_bytes()
    export = [*script, "--export", "--criterion", "margins", "--out", str(tmp_path)]
    done = subprocess.run(export, check=True, capture_output=True, text=True, timeout=300, env=env)
    assert "--install" in done.stdout and TUNED_GAINS_PATH.read_bytes() == shipped  # the shipped file untouched
    gains = tmp_path / "tuned_gains.json"
    entry = json.loads(gains.read_text())["controllers"]["pid_tuned"]
    assert entry["trials"]["complete"] == 3 and entry["budget"]["episodes_total"] == 3
    assert PIDParams.tuned(gains) == SPACES["pid"].params_of(FEASIBLE_PID)


# ---- dead workers, the study's target, a study without its config ----------------------------------------------
@pytest.mark.slow  # ~20-40 s of worker processes; the same path runs by default on PostgreSQL
def test_a_killed_worker_on_sqlite_leaves_nothing_running_and_the_rerun_finishes_the_total(tmp_path):
    from tuning_runs import check_exact_total, kill_one_and_rerun

    result = kill_one_and_rerun(f"sqlite:///{tmp_path / 'shared.db'}", "killed", tmp_path / "out", total=8)
    check_exact_total(result, 8)


def test_a_trial_without_heartbeat_for_the_grace_period_fails_and_runs_again(tmp_path):
    from controllers.study_workers import Heartbeat, ask, reap

    config = TuningConfig(controller="pid", episodes=1)
    storage = make_storage(f"sqlite:///{tmp_path}/s.db", heartbeat_interval=1, grace_period=2)
    study = open_study(storage, "s", config, seed=0)
    (trial,) = ask(study, SPACES["pid"].distributions(), 1, "another-machine:1")  # only its heartbeat tells
    with Heartbeat(study, [trial]):
        time.sleep(2.5)
        assert reap(study) == 0  # alive: its heartbeat goes on
    time.sleep(4.0)  # its worker is gone: twice the grace period since its last heartbeat (slack for a slow host)
    assert reap(study) == 1
    states = [t.state for t in study.get_trials()]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.WAITING]
    assert study.get_trials()[1].params == trial.params
    run_trials(study, config, n_trials=1, batch=1, rollout=FakeRollout(), log=lambda _: None)
    assert study.get_trials()[1].state == optuna.trial.TrialState.COMPLETE  # the retry ran first


def test_total_trials_counts_complete_trials_over_every_worker(tmp_path):
    config = TuningConfig(controller="pid", episodes=1)
    url = f"sqlite:///{tmp_path}/s.db"
    for seed, n_trials in ((0, 3), (1, 100), (2, 100)):
        study = open_study(url, "s", config, seed=seed)
        run_trials(study, config, n_trials=n_trials, batch=2, rollout=FakeRollout(), log=lambda _: None,
                   total_trials=7)  # fmt: skip
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(complete) == len(study.trials) == 7


def test_a_study_left_without_its_config_is_repaired_at_once(tmp_path):
    url = f"sqlite:///{tmp_path}/s.db"
    optuna.create_study(storage=url, study_name="s")  # its creator was killed here
    config = TuningConfig(controller="pid", episodes=1)
    start = time.perf_counter()
    study = open_study(url, "s", config, seed=0)
    assert time.perf_counter() - start < 5.0
    assert json.loads(study.user_attrs["config"]) == json.loads(json.dumps(config.to_dict()))
    run_trials(study, config, n_trials=1, batch=1, rollout=FakeRollout(), log=lambda _: None)
    assert study.trials[0].params == SPACES["pid"].start_values()  # the start gains were enqueued
    with pytest.raises(ValueError, match="config"):
        open_study(url, "s", TuningConfig(controller="pid", episodes=2), seed=0)


def test_the_tune_script_refuses_another_config_in_one_line(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    open_study(url, "pid-simulation-default-cmaes", TuningConfig(controller="pid", episodes=2), seed=0)
    cmd = [sys.executable, str(REPO / "scripts" / "tune_controllers.py"), "--controller", "pid", "--n-trials", "1",
           "--episodes", "1", "--out", str(tmp_path)]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode != 0 and proc.stderr.count("\n") == 1 and "--force" in proc.stderr  # unrecorded files
    proc = subprocess.run([*cmd, "--force"], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode != 0 and proc.stderr.count("\n") == 1 and "was created with config" in proc.stderr


# ---- the simulation criterion ------------------------------------------------------------------------------
def _cell_results(rmse: dict[str, float], crashed: dict[str, int] | None = None, n_seeds: int = 4):
    """Per-cell rollout results of one controller with the given mean RMSE [deg] and crashed episodes."""
    crashed = crashed or {}
    out = {}
    for cell in TUNING_CELLS:
        term = np.zeros((1, n_seeds))
        term[0, : crashed.get(cell.name, 0)] = 1.0
        out[cell.name] = {
            "rmse_deg": np.full((1, n_seeds, 3), rmse.get(cell.name, rmse["nominal"])),
            "terminated": term,
            "survived": 1.0 - 0.5 * term,
        }
    return out


def test_tuning_cells_and_their_roles():
    roles = {c.name: cell_role(c) for c in TUNING_CELLS}
    assert roles["nominal"] == "nominal" and roles["reference_kind=steps"] == "objective"
    for name in ("actuation_latency=10", "actuation_latency=20", "inertia_mismatch=0.7", "inertia_mismatch=1.3",
                 "rotor_loss=0.8"):  # fmt: skip
        assert roles[name] == "bounded"
    assert roles["gust=4"] == "survive"
    stress = [c for c in TUNING_CELLS if c.name.startswith("tune-stress")]
    assert len(stress) == 4 and all(roles[c.name] == "survive" for c in stress)
    assert len(criterion_constraint_names()) == len(TUNING_CELLS) + 5


def test_criterion_feasibility_ratio_bound_and_geometric_objective():
    base = {"nominal": 0.5, "reference_kind=steps": 8.0}
    objective, cons, cells = criterion_scores(_cell_results(base), k=2.0)
    assert objective[0] == pytest.approx(math.sqrt(0.5 * 8.0)) and max(cons[0]) <= 0
    assert cells["crashes"].sum() == 0
    # a plant cell at 2.1x the nominal RMSE violates k = 2 by 0.05; a gust cell at 10x does not count
    _, cons, _ = criterion_scores(_cell_results({**base, "rotor_loss=0.8": 1.05, "gust=4": 5.0}), k=2.0)
    names = criterion_constraint_names()
    violated = {n: v for n, v in zip(names, cons[0]) if v > 0}
    assert list(violated) == ["rotor_loss=0.8.rmse_ratio"] and violated["rotor_loss=0.8.rmse_ratio"] == pytest.approx(
        0.05
    )
    # one crashed episode of four in the steps cell (half the episode flown): infeasible by 1.5/4
    _, cons, cells = criterion_scores(_cell_results(base, {"reference_kind=steps": 1}), k=2.0)
    assert dict(zip(names, cons[0]))["reference_kind=steps.crash"] == pytest.approx(1.5 / 4)
    assert cells["crashes"][0, [c.name for c in TUNING_CELLS].index("reference_kind=steps")] == 1


def test_simulation_study_scores_every_cell_and_records_it(tmp_path):
    config = TuningConfig(controller="pid", episodes=2)
    assert config.criterion == "simulation" and config.seeds == [30_000, 30_001]
    study = open_study(f"sqlite:///{tmp_path}/s.db", "s", config, seed=0)
    calls: list[str] = []

    def rollout(controllers, scenario, seeds, crash_penalty):
        calls.append(scenario.name)
        n = len(controllers)
        rmse = 2.0 if "steps" in scenario.name else 1.0
        return {"rmse_deg": np.full((n, len(seeds), 3), rmse), "terminated": np.zeros((n, len(seeds))),
                "survived": np.ones((n, len(seeds))), "cost": np.full((n, len(seeds)), rmse)}  # fmt: skip

    run_trials(study, config, n_trials=2, batch=2, rollout=rollout, log=lambda _: None)
    assert len(calls) == len(TUNING_CELLS) and calls[0] == "default"  # one call per cell, both trials at once
    trials = study.get_trials()
    for t in trials:
        assert t.value == pytest.approx(math.sqrt(2.0)) and max(t.user_attrs["constraints"]) <= 0
        assert set(t.user_attrs["cell_rmse_deg"]) == {c.name for c in TUNING_CELLS}
        assert "margins" in t.user_attrs  # the margins stay a diagnostic
    assert len(feasible_trials(study)) == 2


def test_tuning_config_rejects_bad_criterion_and_k():
    with pytest.raises(ValueError, match="criterion"):
        TuningConfig(criterion="margin")
    with pytest.raises(ValueError, match="k must"):
        TuningConfig(k=0.5)
    old = TuningConfig(criterion="margins").to_dict()
    del old["criterion"]
    assert TuningConfig.from_dict(old).criterion == "margins"  # a study recorded before the criterion existed


def test_convergence_is_the_running_best_feasible_value(tmp_path):
    from controllers.tuning import convergence

    study = optuna.create_study(storage=f"sqlite:///{tmp_path}/c.db", study_name="c")
    values = [(1005.0, [0.5]), (4.0, [-1.0]), (1001.0, [0.1]), (3.0, [-0.2]), (3.5, [-0.1]), (2.97, [-1.0]),
              (2.5, [0.3]), (2.96, [-1.0])]  # (value, constraints): 2.5 is infeasible  # fmt: skip
    for value, cons in values:
        t = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
        t.set_user_attr("constraints", cons)
        study.tell(t, value)
    h = convergence(study)
    best = [r["best_feasible"] for r in h["trials"]]
    assert math.isnan(best[0]) and best[1:] == [4.0, 4.0, 3.0, 3.0, 2.97, 2.97, 2.96]
    assert h["feasible"] == 5 and h["n"] == 8
    assert h["last_quarter_change"] == pytest.approx((2.97 - 2.96) / 2.96)  # best at trial 6 of 8 vs at 8


def test_prefilter_rejects_an_unstable_linearization_without_rolling_it_out(tmp_path):
    # the PID search's start gains are linearly unstable in yaw only (rate P 150 behind the rotor lag)
    config = TuningConfig(controller="pid", episodes=1, prefilter=True)
    study = open_study(f"sqlite:///{tmp_path}/p.db", "p", config, seed=0)
    study.enqueue_trial(FEASIBLE_PID)  # after the start, which open_study enqueues first
    calls: list[int] = []

    def rollout(controllers, scenario, seeds, crash_penalty):
        calls.append(len(controllers))
        n = len(controllers)
        return {"rmse_deg": np.ones((n, len(seeds), 3)), "terminated": np.zeros((n, len(seeds))),
                "survived": np.ones((n, len(seeds))), "cost": np.ones((n, len(seeds)))}  # fmt: skip

    run_trials(study, config, n_trials=2, batch=2, rollout=rollout, log=lambda _: None)
    unstable, flown = sorted(study.get_trials(), key=lambda t: t.number)
    assert unstable.params == SPACES["pid"].start_values()
    assert unstable.user_attrs["margins"]["yaw.closed_loop_stable"] == 0.0
    assert unstable.user_attrs["margins"]["roll.closed_loop_stable"] == 1.0
    roll, pitch, yaw = unstable.user_attrs["constraints"]
    assert roll == pitch == 0.0 and yaw >= 1.0  # only the unstable axis is named
    assert unstable.value >= INFEASIBLE_COST + 100.0 and "cell_rmse_deg" not in unstable.user_attrs
    assert calls == [1] * len(TUNING_CELLS)  # only the stable candidate was rolled out, in every cell
    assert flown.value == pytest.approx(1.0)


def test_a_search_can_start_from_the_margin_tuned_set():
    from controllers.tuning import search_space

    for name, params in (("pid", PIDParams.margins()), ("ppn_pi", PPNPIParams.margins())):
        space = search_space(TuningConfig(controller=name, start="margins"))
        assert space.params_of(space.start_values()) == params.replace(**SPACES[name].fixed)
        for key, dist in space.distributions().items():
            assert dist.low * SPAN == pytest.approx(space.start_values()[key])  # centred on that set
    assert search_space(TuningConfig(controller="pid")) is SPACES["pid"]
    with pytest.raises(ValueError, match="start must be one of"):
        TuningConfig(start="paper")


def _study_of_two_pid_trials(tmp_path, name: str):
    """A k = 3 PID study with two trials enqueued after the start: rate_p 30 (first) and 20; (config, url,
    study, params of the first, params of the second)."""
    config = TuningConfig(controller="pid", episodes=1, k=3.0)
    url = f"sqlite:///{tmp_path}/s.db"
    study = open_study(url, name, config, seed=0)
    first, second = dict(FEASIBLE_PID, rate_p_rp=30.0), dict(FEASIBLE_PID, rate_p_rp=20.0)
    for params in (first, second):
        study.enqueue_trial(params)
    return config, url, study, first, second


def test_export_chooses_among_the_best_tuning_trials_on_selection_seeds(tmp_path):
    # two feasible trials on the tuning seeds; the better one breaks the rotor-loss bound on the selection seeds
    config, url, study, fragile, sturdy = _study_of_two_pid_trials(tmp_path, "sel")

    def rollout(controllers, scenario, seeds, crash_penalty):
        n, s = len(controllers), len(seeds)
        rmse = np.array([{30.0: 1.0, 20.0: 1.1}.get(c.params.rate_p[0], 1.5) for c in controllers])  # start: 1.5
        if "rotor" in scenario.name and seeds[0] < 30_000:  # selection and held-out seeds, not tuning
            rmse = np.where(rmse == 1.0, 5.0, rmse)
        rmse = np.broadcast_to(rmse[:, None, None], (n, s, 3))
        return {"rmse_deg": rmse, "terminated": np.zeros((n, s)), "survived": np.ones((n, s)),
                "cost": rmse.mean(axis=2)}  # fmt: skip

    run_trials(study, config, n_trials=3, batch=3, rollout=rollout, log=lambda _: None)
    assert len(feasible_trials(study)) >= 2 and feasible_trials(study)[0].params == fragile
    gains = tmp_path / "gains.json"
    entry = export_best(url, "sel", out=gains, validation_episodes=2, selection_episodes=2, candidates=2,
                        rollout=rollout)
    assert PIDParams.tuned(gains) == SPACES["pid"].params_of(sturdy)
    sel = entry["selection"]
    assert sel["seeds"] == [10_000, 10_001] and [c["selection_feasible"] for c in sel["candidates"]] == [False, True]
    assert entry["criterion"]["validation_feasible"]  # the held-out check of the chosen trial


def test_export_walks_down_the_ranking_until_a_pool_holds_a_feasible_candidate(tmp_path):
    # both enqueued trials break the rotor-loss bound on the selection seeds; the third-ranked start does not
    config, url, study, fragile, sturdy = _study_of_two_pid_trials(tmp_path, "walk")

    def rollout(controllers, scenario, seeds, crash_penalty):
        n, s = len(controllers), len(seeds)
        rmse = np.array([{30.0: 1.0, 20.0: 1.1}.get(c.params.rate_p[0], 1.5) for c in controllers])
        if "rotor" in scenario.name and seeds[0] < 30_000:
            rmse = np.where(rmse < 1.5, 5.0, rmse)
        rmse = np.broadcast_to(rmse[:, None, None], (n, s, 3))
        return {"rmse_deg": rmse, "terminated": np.zeros((n, s)), "survived": np.ones((n, s)),
                "cost": rmse.mean(axis=2)}  # fmt: skip

    run_trials(study, config, n_trials=3, batch=3, rollout=rollout, log=lambda _: None)
    ranked = feasible_trials(study)
    assert [t.params for t in ranked[:2]] == [fragile, sturdy] and len(ranked) == 3
    gains = tmp_path / "gains.json"
    entry = export_best(url, "walk", out=gains, validation_episodes=1, selection_episodes=1, candidates=2,
                        rollout=rollout)
    sel = entry["selection"]
    assert [c["selection_feasible"] for c in sel["candidates"]] == [False, False, True]  # two pools scored
    assert sel["chosen_trial"] == ranked[2].number and sel["pool_size"] == 2
    assert PIDParams.tuned(gains) == SPACES["pid"].params_of(ranked[2].params)


def test_export_backs_off_from_the_ratio_bound(tmp_path):
    # both trials are feasible at k = 3; the better one's rotor-loss ratio (2.9) is outside 0.9 k = 2.7
    config, url, study, edgy, inside = _study_of_two_pid_trials(tmp_path, "back-off")
    nominal = {30.0: 1.0, 20.0: 1.1}

    def rollout(controllers, scenario, seeds, crash_penalty):
        n, s = len(controllers), len(seeds)
        ratio = {30.0: 2.9, 20.0: 2.5} if "rotor" in scenario.name else {}
        rmse = np.array([nominal.get(r, 1.5) * ratio.get(r, 1.0) for r in (c.params.rate_p[0] for c in controllers)])
        rmse = np.broadcast_to(rmse[:, None, None], (n, s, 3))
        return {"rmse_deg": rmse, "terminated": np.zeros((n, s)), "survived": np.ones((n, s)),
                "cost": rmse.mean(axis=2)}  # fmt: skip

    run_trials(study, config, n_trials=3, batch=3, rollout=rollout, log=lambda _: None)  # the start, then both
    best = feasible_trials(study)
    assert [t.params for t in best[:2]] == [edgy, inside]
    gains = tmp_path / "gains.json"
    entry = export_best(url, "back-off", out=gains, validation_episodes=1, candidates=2, rollout=rollout)
    assert PIDParams.tuned(gains) == SPACES["pid"].params_of(inside)
    sel = entry["selection"]
    assert sel["ratio_bound"] == pytest.approx(2.7) and best[0].number not in [c["trial"] for c in sel["candidates"]]
    assert entry["criterion"]["validation_feasible"]  # held out against k itself
    export_best(url, "back-off", out=gains, validation_episodes=1, candidates=2, rollout=rollout, back_off=1.0)
    assert PIDParams.tuned(gains) == SPACES["pid"].params_of(edgy)  # no back-off: the best tuning trial
    with pytest.raises(ValueError, match="back_off"):
        export_best(url, "back-off", out=gains, candidates=2, rollout=rollout, back_off=1.2)
    with pytest.raises(ValueError, match="selection_episodes"):
        export_best(url, "back-off", out=gains, candidates=2, rollout=rollout, selection_episodes=0)


def test_a_trial_another_worker_finished_is_not_told_twice(tmp_path):
    # SQLite can hand one enqueued trial to two workers; the second to finish it skips the tell
    import optuna

    from controllers.study_workers import ask, tell

    url = f"sqlite:///{tmp_path}/s.db"
    study = open_study(url, "s", TuningConfig(controller="pid", episodes=1), seed=0)
    mine, other = ask(study, SPACES["pid"].distributions(), 2, "here:1")
    elsewhere = optuna.load_study(storage=url, study_name="s")
    elsewhere.tell(mine.number, 2.0)  # the other worker finished the same trial first
    assert tell(study, mine, 1.0) is False and tell(study, other, 3.0) is True
    values = {t.number: t.value for t in optuna.load_study(storage=url, study_name="s").get_trials()}
    assert values == {mine.number: 2.0, other.number: 3.0}
