"""The delay trade-off (quad_attitude_env.evaluation.tradeoff, scripts/delay_tradeoff.py): the same cell RMSEs as
the selection's, the domination rule and its reasons, recipes aggregated over seeds, and bad input refused first."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quad_attitude_env.delay_cells import DELAY_CELLS, cell_rmse, delay_cells
from quad_attitude_env.evaluation.registry import make_policy
from quad_attitude_env.evaluation.tradeoff import aggregate, figure, markdown, tradeoff, verdict
from quad_attitude_env.scenarios import make_scenario

ROOT = Path(__file__).resolve().parents[1]


def _row(rmse: dict[str, list[float]], crashed: dict[str, list[int]] | None = None, dm=0.02, hard=0) -> dict:
    crashed = crashed or {}
    return {"cells": {c: {"rmse_deg": v, "effort": [0.03] * len(v), "crashed": crashed.get(c, [0] * len(v))}
                      for c, v in rmse.items()}, "hard_crashes": hard, "delay_margin_s": dm,
            "measured_delay_margin_s": dm}  # fmt: skip


REF = _row({c: [0.40, 0.42, 0.38, 0.41] for c in DELAY_CELLS})


def test_a_policy_better_everywhere_with_more_margin_dominates():
    better = _row({c: [0.30, 0.31, 0.29, 0.32] for c in DELAY_CELLS}, dm=0.025)
    v = verdict(better, REF)
    assert v["dominates"] and v["why_not"] == []
    assert v["ratio"]["+20 ms"] == pytest.approx(0.305 / 0.4025)


def test_each_failed_condition_is_named():
    rmse = {c: [0.30, 0.31, 0.29, 0.32] for c in DELAY_CELLS}
    rmse["+20 ms"] = [0.5, 0.5, 0.5, 0.5]  # 1.24x
    worse = _row(rmse, crashed={"10 + 10 ms": [0, 1, 0, 0]}, dm=0.01, hard=2)
    why = verdict(worse, REF)["why_not"]
    assert "1.24x at +20 ms" in why and "crashes at 10 + 10 ms" in why and "2 crashes on hard" in why
    assert "measured delay margin 10.0 ms below the reference's 20.0" in why
    assert "linear delay margin 10.0 ms below the reference's 20.0" in why
    assert "does not beat it nominally" in verdict(REF, REF)["why_not"]


def test_a_recipe_counts_its_dominating_seeds_and_takes_the_iqm():
    good = _row({c: [0.30, 0.31, 0.29, 0.32] for c in DELAY_CELLS}, dm=0.03)
    rows = [good, good, REF]
    agg = aggregate(rows, [verdict(r, REF) for r in rows])
    assert agg["dominating_seeds"] == 2 and agg["seeds"] == 3
    iqm, lo, hi = agg["cells"]["nominal"]["iqm_deg"]
    assert lo <= iqm <= hi and 0.29 <= iqm <= 0.42


def test_the_table_agrees_with_the_selections_cell_rmse():
    seeds = [3, 4]
    pid, margins = make_policy("pid"), make_policy("pid_margins")
    result = tradeoff({"pid": pid, "pid_margins": margins}, {"study": [("seed_0", margins)]}, seeds=seeds,
                      hard_seeds=seeds)  # fmt: skip
    direct = cell_rmse(margins, delay_cells(make_scenario("default")), seeds)
    row = result["policies"]["pid_margins"]
    for cell, value in direct.items():
        assert np.mean(row["cells"][cell]["rmse_deg"]) == pytest.approx(value, rel=1e-12)
    pid_row = result["policies"]["pid"]
    assert pid_row["delay_margin_s"] > 0.02 and pid_row["measured_delay_margin_s"] > 0.02  # the PID's: ~25-27 ms
    table = markdown(result, shipped=["pid_margins"])
    assert "`pid_margins` *" in table and "**study** (IQM, 1 seeds)" in table
    assert figure(result)[:4] == b"\x89PNG"


def test_the_script_refuses_an_unknown_policy_before_any_work(tmp_path: Path):
    cmd = [sys.executable, str(ROOT / "scripts" / "delay_tradeoff.py"), "--policies", "pidd", "--out", str(tmp_path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert "pidd" in proc.stderr and "pid" in proc.stderr.splitlines()[-1]
    assert not any(tmp_path.iterdir())


def test_the_script_refuses_a_folder_without_an_agent_in_one_line(tmp_path: Path):
    empty = tmp_path / "run"
    empty.mkdir()
    script = str(ROOT / "scripts" / "delay_tradeoff.py")
    cmd = [sys.executable, script, "--policies", str(empty), "--out", str(tmp_path / "o")]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1
    assert "no saved agent found" in proc.stderr and not (tmp_path / "o").exists()


def test_a_missing_path_is_named_as_a_missing_file_not_an_unknown_policy():
    from quad_attitude_env.evaluation.registry import check_spec

    with pytest.raises(ValueError, match="'runs/nope': no such file or directory"):
        check_spec("runs/nope")
    with pytest.raises(ValueError, match="unknown policy 'pidd'"):
        check_spec("pidd")
