"""Margin-aware checkpoint selection (agents.selection): the delay cells, the score, the recipe key, and a run that
keeps its best-scoring policy with the learning curve off."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from script_runs import recipe_file, train_meta

from agents.config import read_hyperparams
from agents.selection import SelectionRule
from quad_attitude_env.delay_cells import DELAY_CELLS, delay_cells, delay_score
from quad_attitude_env.scenarios import make_scenario


def test_delay_cells_shift_the_scenarios_own_latency_ranges():
    cells = delay_cells(make_scenario("default"))  # actuation 1-5 ms, sensing 2-6 ms
    assert list(cells) == list(DELAY_CELLS)
    assert cells["nominal"] == make_scenario("default")
    np.testing.assert_allclose(cells["+20 ms"].disturbances.latency.ranges(), ((0.021, 0.025), (0.002, 0.006)))
    np.testing.assert_allclose(cells["10 + 10 ms"].disturbances.latency.ranges(), ((0.011, 0.015), (0.012, 0.016)))


def test_the_score_is_the_worst_cell_ratio_and_a_crash_is_infinite():
    reference = {"nominal": 0.4, "+10 ms": 0.5}
    assert delay_score({"nominal": 0.2, "+10 ms": 0.6}, reference) == pytest.approx(1.2)
    assert delay_score({"nominal": 0.2, "+10 ms": math.inf}, reference) == math.inf


def test_a_bad_select_entry_names_the_field(tmp_path: Path):
    with pytest.raises(ValueError, match="select.every must be an integer >= 1"):
        SelectionRule.from_dict({"every": 0})
    with pytest.raises(ValueError, match=r"unknown select field\(s\) \['often'\]"):
        SelectionRule.from_dict({"often": 3})
    path = tmp_path / "bad.yml"
    path.write_text("QuadAttitude-v0:\n  select: {episodes: -1}\n")
    with pytest.raises(ValueError, match="bad.yml: select.episodes"):
        read_hyperparams(path)


def test_a_run_keeps_its_best_scoring_policy_with_the_learning_curve_off(tmp_path: Path):
    path = recipe_file(tmp_path / "selecting.yml", "fast", select={"every": 256, "episodes": 1})
    out = tmp_path / "run"
    flags = ["--timesteps", "1024", "--n-envs", "2", "--eval-freq", "0", "--checkpoint-freq", "100000", "--no-progress"]
    meta = train_meta(out, "--hyperparams", str(path), *flags, "--env-kwargs", '{"episode_seconds": 1}')
    selection = meta["selection"]
    steps = [h["step"] for h in selection["history"]]
    assert steps[0] == 0 and len(steps) >= 5 and steps[-1] == meta["num_timesteps"]  # the start, every 256, the end
    best = min(selection["history"], key=lambda h: h["score"])
    assert selection["chosen"] == best["step"]
    assert set(selection["reference_rmse_mean_deg"]) == set(DELAY_CELLS)
    assert json.loads((out / "selection.json").read_text())["chosen"] == best["step"]
    if best["step"] != meta["num_timesteps"]:  # the result is the selected policy, not the last one
        assert (out / "model.zip").read_bytes() == (out / "selected" / "model.zip").read_bytes()


def test_with_margin_the_score_counts_the_pids_measured_delay_margin_over_the_policys():
    from agents.selection import Selector
    from controllers import CascadePID
    from quad_attitude_env.env import QuadAttitudeEnv

    with pytest.raises(ValueError, match="select.margin must be true or false"):
        SelectionRule.from_dict({"margin": "yes"})
    selector = Selector(SelectionRule(episodes=1, margin=True), "default")
    assert 0.02 < selector.reference_margin < 0.03  # the PID's measured ~25 ms
    env = QuadAttitudeEnv("default")
    slow = CascadePID.from_env(env, "margins")
    env.close()
    selector.score(slow, 0)
    entry = selector.history[-1]
    ratio = selector.reference_margin / entry["measured_delay_margin_s"]
    assert entry["score"] == pytest.approx(max(ratio, delay_score(entry["rmse_mean_deg"], selector.reference)))
    assert selector.record()["rule"].endswith("counts as one more ratio")
