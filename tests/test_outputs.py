"""Outputs never overwrite: default --out from the configuration, a different configuration refused unless
--force; summary.md against the reference policy; the suites' batched cells equal cell-by-cell evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from script_runs import run_script

from quad_attitude_env.evaluation import evaluate, make_policy
from quad_attitude_env.evaluation import robustness as S
from quad_attitude_env.evaluation.batch import rollout_cells
from quad_attitude_env.evaluation.outputs import (
    CONFIG_NAME,
    OutputMismatch,
    check_config,
    claim,
    config_digest,
    default_out,
)
from quad_attitude_env.evaluation.reports import summarize, summary_markdown
from quad_attitude_env.scenarios import make_scenario
from quad_attitude_env.serialization import json_dumps

CONFIG = {"command": "evaluate", "scenario": "default", "episodes": 20}


def test_default_out_is_the_documented_one_for_the_default_run_and_names_what_differs():
    assert default_out("results/default", CONFIG, CONFIG) == "results/default"
    other = {**CONFIG, "episodes": 5, "policies": ["pid", "ppo", "runs/my-agent/"]}
    out = default_out("results/default", other, CONFIG)
    assert out == f"results/default-episodes5-pid+ppo+my_agent-{config_digest(other)}"
    assert default_out("results/default", other, CONFIG) == out  # a function of the configuration
    assert default_out("results/default", {**other, "episodes": 6}, CONFIG) != out
    assert config_digest({"a": 1, "b": [1, 2]}) == config_digest({"b": [1, 2], "a": 1})


def test_claim_records_the_configuration_and_refuses_another_unless_forced(tmp_path: Path):
    out = tmp_path / "out"
    with claim(out, config=CONFIG):
        (out / "episodes.csv").write_text("rows")
    assert json.loads((out / CONFIG_NAME).read_text())["digest"] == config_digest(CONFIG)
    with claim(out, config=CONFIG):  # the same configuration again: allowed
        pass
    with pytest.raises(OutputMismatch, match=r"differs in: episodes\).*--force"):
        with claim(out, config={**CONFIG, "episodes": 2}):
            pass
    assert (out / "episodes.csv").read_text() == "rows"
    with claim(out, config={**CONFIG, "episodes": 2}, force=True):
        pass
    assert json.loads((out / CONFIG_NAME).read_text())["config"]["episodes"] == 2
    check_config(out, {**CONFIG, "episodes": 3}, ignore=("episodes",))  # e.g. a resumed run's budget


def test_unrecorded_files_are_refused_and_a_failed_run_leaves_nothing(tmp_path: Path):
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "summary.md").write_text("old")
    with pytest.raises(OutputMismatch, match="without a recorded configuration"):
        check_config(legacy, CONFIG)
    new = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError):
        with claim(new, config=CONFIG):
            raise RuntimeError("failed before writing anything")
    assert not (tmp_path / "new").exists()


def test_evaluate_refuses_another_configuration_in_one_line_and_defaults_follow_it(tmp_path: Path):
    out = tmp_path / "out"
    base = ["--policies", "zero", "--episodes", "1", "--episode-seconds", "0.2", "--no-plots", "--quiet"]
    assert run_script("evaluate.py", *base, "--out", str(out)).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    proc = run_script("evaluate.py", *base, "--seed-offset", "3", "--out", str(out))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "seed_offset" in lines[0] and "--force" in lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the earlier output is untouched
    forced = run_script("evaluate.py", *base, "--seed-offset", "3", "--out", str(out), "--force")
    assert forced.returncode == 0 and ",3," in (out / "episodes.csv").read_text()


def test_summary_md_pairs_every_policy_with_the_reference_only():
    res = evaluate(["zero", "pid", "ppn_pi_tuned"], "default", seeds=range(3), episode_seconds=0.5)
    summary = summarize(res, n_boot=50, reference="pid")
    assert summary["reference"] == "pid" and set(summary["vs_reference"]) == {"zero", "ppn_pi_tuned"}
    assert len(summary["paired"]) == 3  # every pair stays in summary.json
    text = summary_markdown(res, summary, {})
    assert "| metric | zero − pid | ppn_pi_tuned − pid |" in text and "zero - ppn_pi_tuned" not in text
    d = summary["vs_reference"]["zero"]["rmse_mean_deg"]["mean_diff"]
    assert d == pytest.approx(float((res.column("rmse_mean_deg", "zero") - res.column("rmse_mean_deg", "pid")).mean()))
    assert summarize(res, n_boot=50, reference="ppo")["reference"] == "zero"  # not evaluated: the first policy


def test_batched_cells_give_the_rows_of_cell_by_cell_evaluation():
    base = make_scenario("default", episode_seconds=0.6)
    names = ["zero", "pid", "ppn_pi", "ppo", "residual_pid"]  # with and without desired rates; crashes (ppn_pi)
    built = {n: make_policy(n) for n in names}
    cells = S._cell_scenarios(base, S.ROBUSTNESS_AXES, ())[::4]
    seeds = [0, 1, 2]
    ticks = []
    batched = {}
    for group, rows, _ in rollout_cells(
        built, cells, seeds, max_rows=len(names) * len(seeds) * 3, progress=ticks.append
    ):
        assert len(group) <= 3
        batched.update(rows)
    assert sum(ticks) == pytest.approx(len(cells))
    for name, scenario in cells:
        one = evaluate(dict(built), scenario=scenario, seeds=seeds, keep_trajectories=False).rows
        assert json_dumps(batched[name]) == json_dumps(one), name


def test_commands_in_order_leave_every_earlier_output_as_it_was(tmp_path: Path):
    """The documented sequence: the main evaluation, then variants without --out; each lands in its own
    directory and the earlier ones stay byte-identical."""
    import os
    import subprocess
    import sys

    from script_runs import ROOT

    small = ["--policies", "zero", "pid", "--episodes", "1", "--episode-seconds", "0.3", "--no-plots", "--quiet"]
    commands = [
        small,
        [*small, "--disturbances", '{"gust": false}'],
        [*small, "--reference", '{"kind": "steps"}'],
        [*small, "--scenario", "seed"],
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    snapshots: list[dict[str, bytes]] = []
    for argv in commands:
        proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), *argv], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        for snap in snapshots:  # every earlier output unchanged
            assert {p: (tmp_path / p).read_bytes() for p in snap} == snap
        seen = {name for snap in snapshots for name in snap}
        files = [p for p in (tmp_path / "results").rglob("*") if p.is_file()]
        snapshots.append({str(p.relative_to(tmp_path)): p.read_bytes() for p in files
                          if str(p.relative_to(tmp_path)) not in seen})  # fmt: skip
    dirs = sorted(p.name for p in (tmp_path / "results").iterdir())
    assert len(dirs) == len(commands) and all(d.startswith(("default-", "seed-")) for d in dirs), dirs
