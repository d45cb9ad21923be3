"""Training-seed studies: seed lists, the per-seed commands, the selection rule, rliable's aggregates, the curves."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from agents.study import parse_seeds, strip_flags
from quad_attitude_env.evaluation import study as ST


def test_parse_seeds_ranges_lists_and_errors():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0-2,7") == [0, 1, 2, 7]
    for bad in ("", "a", "3-", "1,1", "-2"):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)


def test_each_seed_gets_the_command_without_the_study_flags():
    argv = ["--hyperparams", "fast", "--seeds", "0-4", "--out=runs/x", "--jobs", "2", "--resume", "--ship", "a"]
    assert strip_flags(argv) == ["--hyperparams", "fast"]


def test_selection_is_the_median_validation_seed_never_an_evaluation_seed():
    assert ST.select_seed({0: 0.5, 1: 0.3, 2: 0.9, 3: 0.4, 4: 0.7}) == 0
    assert ST.select_seed({0: 0.5, 1: 0.3, 2: 0.9, 3: 0.4}) == 3  # lower median of an even count
    assert "10000" in ST.SELECTION_RULE


def test_iqm_interval_and_probability_of_improvement():
    rng = np.random.default_rng(0)
    scores = 1.0 + 0.1 * rng.standard_normal((5, 20))
    iqm, lo, hi = ST.iqm_interval(scores, reps=500)
    assert iqm == pytest.approx(stats.trim_mean(scores.ravel(), 0.25))
    assert lo < iqm < hi
    assert ST.probability_of_improvement(scores, scores.max(axis=0, keepdims=True) + 1) == 1.0
    assert ST.probability_of_improvement(scores, scores.min(axis=0, keepdims=True) - 1) == 0.0


def test_learning_curves_share_a_grid_and_stop_at_each_runs_end(tmp_path):
    for k, top in enumerate((100.0, 50.0)):
        run = tmp_path / f"seed_{k}"
        run.mkdir()
        rows = ["timesteps,wall_s,rmse_mean_deg,return,terminations"]
        rows += [f"{int(t * 1000)},{t},{10.0 / (1 + t)},0,0" for t in np.linspace(0, top, 6)]
        (run / "learning_curve.csv").write_text("\n".join(rows) + "\n")
    curves = ST.learning_curves([tmp_path / "seed_0", tmp_path / "seed_1"], points=11)
    assert curves["wall_s"][-1] == 100.0 and curves["wall_s_rmse"].shape == (2, 11)
    assert np.isnan(curves["wall_s_rmse"][1, -1]) and np.isfinite(curves["wall_s_rmse"][0, -1])
    text = ST.curves_csv(curves)
    assert text.startswith("axis,x,median_rmse_deg") and text.count("\n") == 1 + 2 * 11
    assert ST.curves_figure(curves, {"pid": 0.4}, "t")[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_a_study_trains_each_seed_and_writes_its_report(tmp_path):
    from tests.script_runs import run_script

    hp = tmp_path / "tiny.yml"
    hp.write_text(
        "QuadAttitude-v0:\n  env_kwargs: {scenario: default, episode_seconds: 1}\n  n_envs: 4\n  n_timesteps: 512\n"
        "  policy: MlpPolicy\n  n_steps: 64\n  batch_size: 128\n  n_epochs: 1\n"
        "  policy_kwargs: 'dict(net_arch=dict(pi=[8], vf=[8]))'\n  select: {every: 256, episodes: 1}\n"
    )
    out = tmp_path / "study"
    args = ("--hyperparams", str(hp), "--seeds", "0-1", "--out", str(out), "--eval-freq", "256", "--eval-episodes", "1")
    run_script("train_ppo.py", *args, timeout=900).check_returncode()
    study = json.loads((out / "study.json").read_text())
    assert set(study["runs"]) == {"seed_0", "seed_1"} and study["selected_seed"] in (0, 1)
    assert study["selection_rule"] == ST.DELAY_SELECTION_RULE  # a recipe with margin-aware selection
    scores = {v["seed"]: v["validation_delay"] for v in study["runs"].values()}
    assert study["selected_seed"] == ST.select_by_delay(scores)
    for name in ("study.md", "learning_curves.csv", "learning_curves.png"):
        assert (out / name).exists()


def test_the_delay_rule_picks_the_lowest_score_then_the_lower_nominal():
    table = {0: (0.9, 0.3), 1: (0.8, 0.35), 2: (0.8, 0.31), 3: (math.inf, 0.2)}  # seed: (score, nominal RMSE)
    scores = {s: {"score": a, "rmse_mean_deg": {"nominal": b}} for s, (a, b) in table.items()}
    assert ST.select_by_delay(scores) == 2


def test_a_shipped_agent_records_its_study():
    from quad_attitude_env.evaluation.shipping import study_record

    run = {"validation_rmse_deg": 0.3, "wall_time_s": 50.0, "steps": 10, "scenarios": {"default": {"crashes": 0}},
           "validation_delay": {"score": 0.8}}  # fmt: skip
    study = {"runs": {f"seed_{s}": {**run, "seed": s} for s in range(5)}, "reference": "pid", "selected_seed": 3,
             "selection_rule": ST.DELAY_SELECTION_RULE, "evaluation_seeds": [0, 1], "aggregate": {}}  # fmt: skip
    record = study_record(study)
    assert record["training_seeds"] == [0, 1, 2, 3, 4] and record["selected_seed"] == 3
    assert record["per_seed"]["3"]["validation_delay"]["score"] == 0.8
    assert record["selection_rule"].startswith("the training seed with the lowest delay score")
